//! The statistics against scipy reference values (tests/fixtures/scipy.json,
//! made by tests/fixtures/make_fixtures.py) and against the paper's own
//! Table factorial figures.

use analysis::bootstrap::{self, Method, Settings};
use analysis::describe::{mean_sd, percent_change};
use analysis::factorial::{Cells, decompose};
use analysis::speed::{Episode, compare};
use analysis::table::CsvTable;
use analysis::ttest::{self, Alternative};
use serde_json::Value;

fn fixture() -> Value {
    let p = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/scipy.json");
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn vec(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

/// A t-test's result against scipy's for each alternative (`fixture[key]`).
fn assert_matches_scipy(key: &str, n: usize, test: impl Fn(Alternative) -> ttest::TTest) {
    let f = fixture();
    for (name, alt) in [
        ("two-sided", Alternative::TwoSided),
        ("less", Alternative::Less),
        ("greater", Alternative::Greater),
    ] {
        let want = &f[key][name];
        let got = test(alt);
        assert_eq!(got.n, n, "{key} {name}");
        assert!(
            close(got.t, want["t"].as_f64().unwrap(), 1e-10),
            "{key} {name} t"
        );
        assert!(
            close(got.df, want["df"].as_f64().unwrap(), 1e-10),
            "{key} {name} df"
        );
        assert!(
            close(got.p, want["p"].as_f64().unwrap(), 1e-8),
            "{key} {name} p {} vs {}",
            got.p,
            want["p"]
        );
        for (g, w) in [
            (got.ci_low, &want["ci_low"]),
            (got.ci_high, &want["ci_high"]),
        ] {
            match (g, w.as_f64()) {
                (Some(g), Some(w)) => assert!(close(g, w, 1e-8), "{key} {name} ci {g} vs {w}"),
                (None, None) => {}
                other => panic!("{key} {name}: interval ends differ: {other:?}"),
            }
        }
    }
}

#[test]
fn paired_t_matches_scipy_ttest_rel() {
    let f = fixture();
    let (a, b) = (vec(&f["a"]), vec(&f["b"]));
    assert_matches_scipy("paired_t", 5, |alt| {
        ttest::paired(&a, &b, alt, 0.95).unwrap()
    });
    assert!(ttest::paired(&a, &b[..4], Alternative::TwoSided, 0.95).is_err());
}

#[test]
fn welch_t_matches_scipy_ttest_ind_with_unequal_variances() {
    let f = fixture();
    let (x, b) = (vec(&f["welch_t"]["x"]), vec(&f["b"]));
    assert_matches_scipy("welch_t", 8, |alt| ttest::welch(&x, &b, alt, 0.95).unwrap());
    // One traversal has no variance to test against.
    assert!(ttest::welch(&x, &b[..1], Alternative::TwoSided, 0.95).is_err());
}

#[test]
fn one_sample_t_matches_scipy() {
    let f = fixture();
    let x = vec(&f["one_sample"]["x"]);
    let got = ttest::one_sample(&x, Alternative::Less, 0.95).unwrap();
    assert!(close(got.t, f["one_sample"]["t"].as_f64().unwrap(), 1e-10));
    assert!(close(got.p, f["one_sample"]["p"].as_f64().unwrap(), 1e-8));
}

#[test]
fn bootstrap_intervals_match_scipy_within_resampling_noise() {
    let f = fixture();
    let c = vec(&f["c"]);
    for (name, method) in [
        ("percentile", Method::Percentile),
        ("basic", Method::Basic),
        ("BCa", Method::Bca),
    ] {
        let want = &f["bootstrap"][name];
        let s = Settings {
            method,
            resamples: 50_000,
            confidence: 0.9,
            seed: 7,
        };
        let got = bootstrap::mean_interval(&c, &s).unwrap();
        let (lo, hi) = (
            want["low"].as_f64().unwrap(),
            want["high"].as_f64().unwrap(),
        );
        // Monte Carlo error of an interval end at 50k resamples is ~0.005 here.
        assert!(
            (got.low - lo).abs() < 0.02,
            "{name} low {} vs scipy {lo}",
            got.low
        );
        assert!(
            (got.high - hi).abs() < 0.02,
            "{name} high {} vs scipy {hi}",
            got.high
        );
        // Seeded: the same seed gives the same interval, another seed another.
        assert_eq!(bootstrap::mean_interval(&c, &s).unwrap(), got);
        assert_ne!(
            bootstrap::mean_interval(&c, &Settings { seed: 8, ..s }).unwrap(),
            got
        );
    }
    // BCa and percentile differ on this skewed sample, as they should.
    let p = bootstrap::mean_interval(
        &c,
        &Settings {
            method: Method::Percentile,
            resamples: 20_000,
            confidence: 0.9,
            seed: 1,
        },
    )
    .unwrap();
    let b = bootstrap::mean_interval(
        &c,
        &Settings {
            method: Method::Bca,
            resamples: 20_000,
            confidence: 0.9,
            seed: 1,
        },
    )
    .unwrap();
    assert_ne!(p.low, b.low);
    // Paired resampling is the bootstrap of the differences.
    let (x, y) = (vec(&f["a"]), vec(&f["b"]));
    let s = Settings {
        method: Method::Percentile,
        resamples: 1000,
        confidence: 0.95,
        seed: 3,
    };
    let d: Vec<f64> = x.iter().zip(&y).map(|(p, q)| p - q).collect();
    assert_eq!(
        bootstrap::paired_difference(&x, &y, &s).unwrap(),
        bootstrap::mean_interval(&d, &s).unwrap()
    );
}

#[test]
fn factorial_reproduces_the_papers_table() {
    // Per-seed effects whose mean ± s.d. are the speed-matched column of
    // tab:factorial: curriculum −3.75 ± 2.68, AMP −11.67 ± 5.30, interaction
    // −3.24 ± 1.96 (values m + s·(−1, 0, 1) have exactly that mean and s.d.).
    let spread = [-1.0, 0.0, 1.0];
    let cells: Vec<Cells> = (0..3)
        .map(|i| {
            let ea = -3.75 + 2.68 * spread[i];
            let eb = -11.67 + 5.30 * spread[(i + 1) % 3];
            let int = -3.24 + 1.96 * spread[(i + 2) % 3];
            let base = 0.5 + 0.01 * i as f64;
            Cells {
                seed: i as u64,
                y: [
                    [base, base * (1.0 + eb / 100.0)],
                    [
                        base * (1.0 + ea / 100.0),
                        base * (1.0 + (ea + eb + int) / 100.0),
                    ],
                ],
            }
        })
        .collect();
    let f = decompose(&cells).unwrap();
    assert!(close(f.effect_a.mean, -3.75, 1e-9) && close(f.effect_a.sd, 2.68, 1e-9));
    assert!(close(f.effect_b.mean, -11.67, 1e-9) && close(f.effect_b.sd, 5.30, 1e-9));
    assert!(
        close(f.additive.mean, -15.42, 1e-9),
        "additive {}",
        f.additive.mean
    );
    assert!(close(f.interaction.mean, -3.24, 1e-9) && close(f.interaction.sd, 1.96, 1e-9));
    assert!(close(f.both.mean, -18.66, 1e-9));
    // The paper: one-sample t = −2.87, one-sided p ≈ 0.05 (scipy: −2.8632, 0.05170).
    assert!(
        close(f.interaction_t, -2.863_185, 1e-5),
        "t {}",
        f.interaction_t
    );
    assert!(
        close(f.interaction_p_less, 0.051_700, 1e-3),
        "p {}",
        f.interaction_p_less
    );
    assert!(decompose(&cells[..1]).is_err());
}

#[test]
fn speed_matching_bins_the_common_range_with_equal_weight() {
    let ep = |c: &str, seed, speed, value| Episode {
        condition: c.into(),
        seed,
        speed,
        value,
    };
    // A realises 0.5–1.2 m/s, B 0.8–1.5: common range [0.8, 1.2], bins of 0.2.
    // A: bin [0.8, 1.0) values 1 and 3 (mean 2), bin [1.0, 1.2] value 4 → (2 + 4)/2 = 3.
    // B: bin 1 value 2, bin 2 values 2 and 6 (mean 4) → 3 … per seed.
    let eps = vec![
        ep("A", 1, 0.5, 100.0), // outside the common range: ignored
        ep("A", 1, 0.85, 1.0),
        ep("A", 1, 0.95, 3.0),
        ep("A", 1, 1.1, 4.0),
        ep("A", 1, 1.2, 4.0),
        ep("B", 1, 0.8, 2.0),
        ep("B", 1, 1.05, 2.0),
        ep("B", 1, 1.15, 6.0),
        ep("B", 1, 1.5, 100.0),
        ep("A", 2, 0.9, 5.0),
        ep("A", 2, 1.1, 7.0),
        ep("B", 2, 0.9, 1.0),
        ep("B", 2, 1.1, 1.0),
    ];
    let r = compare(&eps, 0.2, None).unwrap();
    assert!(close(r.range[0], 0.8, 1e-12) && close(r.range[1], 1.2, 1e-12));
    assert_eq!(r.bins, 2);
    assert!(close(r.per_seed["A"][&1], 3.0, 1e-12));
    assert!(close(r.per_seed["A"][&2], 6.0, 1e-12));
    assert!(close(r.per_seed["B"][&1], 3.0, 1e-12));
    assert!(close(r.conditions["A"].mean, 4.5, 1e-12));
    assert!(close(r.conditions["A"].sd, (4.5f64).sqrt(), 1e-12));
    // No common range: an error that says so.
    let disjoint = vec![ep("A", 1, 0.5, 1.0), ep("B", 1, 1.5, 1.0)];
    assert!(
        compare(&disjoint, 0.1, None)
            .unwrap_err()
            .to_string()
            .contains("share no")
    );
}

#[test]
fn speed_matching_names_a_run_with_no_episode_in_the_common_range() {
    let ep = |c: &str, seed, speed| Episode {
        condition: c.into(),
        seed,
        speed,
        value: 1.0,
    };
    // B seed 2 stands (0.01 m/s): B's range still covers A's [0.8, 1.0] through seed 1,
    // but no bin holds an episode of B seed 2, whatever the bins' width.
    let standing = vec![
        ep("A", 1, 0.8),
        ep("A", 1, 1.0),
        ep("A", 2, 0.9),
        ep("B", 1, 0.0),
        ep("B", 1, 0.95),
        ep("B", 1, 1.1),
        ep("B", 2, 0.01),
    ];
    let e = compare(&standing, 0.1, Some([0.5, 1.4]))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("B seed 2 has no episode") && e.contains("leave it out") && !e.contains("widen"),
        "{e}"
    );
    // Every run in the range but in different bins: then wider bins help.
    // Common range [0.85, 1.0]: A's 0.85 and B's 1.0 fall in different 0.1 bins.
    let apart = vec![
        ep("A", 1, 0.85),
        ep("A", 1, 1.15),
        ep("B", 1, 0.8),
        ep("B", 1, 1.0),
    ];
    let e = compare(&apart, 0.1, Some([0.5, 1.4]))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("widen the bins")
            && e.contains("0.1 m/s bin")
            && e.contains("fewest bins populated: A seed 1 (1 of 2), B seed 1 (1 of 2)"),
        "{e}"
    );
    assert!(compare(&apart, 1.0, Some([0.5, 1.4])).is_ok());
}

#[test]
fn mean_sd_and_percent_change() {
    let m = mean_sd(&[1.0, 2.0, 3.0, 4.0]).unwrap();
    assert_eq!(m.mean, 2.5);
    assert!(close(m.sd, (5.0f64 / 3.0).sqrt(), 1e-12));
    // Full vs baseline at 1.0 m/s in tab:appd1: 0.4051 vs 0.4487 → −9.7 %.
    assert!(close(percent_change(0.4487, 0.4051).unwrap(), -9.717, 1e-3));
    assert!(percent_change(0.0, 1.0).is_err());
    assert!(mean_sd(&[]).is_err());
}

#[test]
fn csv_errors_name_the_column_and_row() {
    let dir = std::env::temp_dir().join(format!("analysis-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("t.csv");
    std::fs::write(&p, "seed,cot\n1,0.45\n2,abc\n").unwrap();
    let t = CsvTable::read(&p).unwrap();
    let e = t.numbers("cot").unwrap_err().to_string();
    assert!(
        e.contains("column `cot`") && e.contains("row 2") && e.contains("abc"),
        "{e}"
    );
    let e = t.numbers("speed").unwrap_err().to_string();
    assert!(
        e.contains("no column `speed`") && e.contains("seed, cot"),
        "{e}"
    );
    assert_eq!(t.integers("seed").unwrap(), vec![1, 2]);
    let _ = std::fs::remove_dir_all(dir);
}
