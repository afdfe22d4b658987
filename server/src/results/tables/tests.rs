//! Tests of the tables on constructed records.

use super::hardware::*;
use crate::results::records::*;
use crate::results::reduce::*;
use crate::results::tables::*;
use crate::results::*;
use crate::store::StudyEpisode;
use analysis::bootstrap;
use analysis::emergence::Curve;
use analysis::report::Cell;
use analysis::ttest;
use analysis::ttest::Alternative;
use locomotion::run::CONVERGENCE_PROTOCOL;
use locomotion::spec::AmpReward;
use protocol::EpisodeRow;
use serde_json::json;
use std::collections::BTreeMap;

fn ep(condition: &str, seed: u64, speed: f64, i: i64, cot: f64, fell: bool) -> StudyEpisode {
    StudyEpisode {
        condition: condition.into(),
        seed,
        row: EpisodeRow {
            protocol: FIXED_SPEED.into(),
            speed,
            episode: i,
            record: typed(json!({
                "terminated": fell, "tracking_error": 0.1, "mean_speed": speed,
                "cot": cot, "cot_pos": cot * 0.6, "cot_neg": cot * 0.4,
                "gait_symmetry": 0.9, "positive_work_ratio": 0.6,
            })),
        },
    }
}

fn labels() -> Vec<(String, String)> {
    vec![
        ("flat".into(), "Flat".into()),
        ("pdw".into(), "Slope + VB + PW".into()),
    ]
}

#[test]
fn summary_averages_seeds_first_then_reports_mean_and_sd() {
    // Seed 1 has two episodes (CoT 0.4 and 0.6 → 0.5), seed 2 one (0.7):
    // across seeds mean 0.6, s.d. √0.02.
    let eps = vec![
        ep("flat", 1, 1.0, 0, 0.4, false),
        ep("flat", 1, 1.0, 1, 0.6, true),
        ep("flat", 2, 1.0, 0, 0.7, false),
    ];
    let t = build(
        "summary",
        "forward",
        &labels(),
        &Inputs {
            episodes: &eps,
            curves: &[],
            tilts: &BTreeMap::new(),
            factors: &BTreeMap::new(),
            full: None,
            tilt_pairs: &[],
            amp_rewards: &BTreeMap::new(),
            traversals: &[],
        },
    )
    .unwrap();
    assert_eq!(t.rows.len(), 1);
    let row = &t.rows[0];
    assert_eq!(row[0], Cell::Text("Flat".into()));
    assert_eq!(row[2], Cell::Count(2));
    let Cell::MeanSd(cot) = &row[6] else {
        panic!("{row:?}")
    };
    assert!((cot.mean - 0.6).abs() < 1e-12 && (cot.sd - 0.02f64.sqrt()).abs() < 1e-12);
    // Survival per seed: 0.5 and 1.0.
    let Cell::MeanSd(surv) = &row[3] else {
        panic!()
    };
    assert!((surv.mean - 0.75).abs() < 1e-12);
    assert_eq!(
        row[10],
        Cell::MeanSd(analysis::describe::MeanSd { mean: 0.6, sd: 0.0 })
    );
}

#[test]
fn cot_vs_baseline_pairs_seeds_and_reports_the_reduction() {
    let mut eps = Vec::new();
    for (seed, base, new) in [(1, 0.60, 0.54), (2, 0.62, 0.55), (3, 0.58, 0.53)] {
        eps.push(ep("flat", seed, 1.0, 0, base, false));
        eps.push(ep("pdw", seed, 1.0, 0, new, false));
    }
    let t = build(
        "cot_vs_baseline",
        "forward",
        &labels(),
        &Inputs {
            episodes: &eps,
            curves: &[],
            tilts: &BTreeMap::new(),
            factors: &BTreeMap::new(),
            full: None,
            tilt_pairs: &[],
            amp_rewards: &BTreeMap::new(),
            traversals: &[],
        },
    )
    .unwrap();
    assert_eq!(t.rows.len(), 1);
    let r = &t.rows[0];
    assert_eq!(r[2], Cell::Count(3));
    let Cell::Number(red) = r[5] else { panic!() };
    assert!(
        (red - 100.0 * (0.60 - 1.62 / 3.0) / 0.60).abs() < 1e-9,
        "{red}"
    );
    let Cell::Number(p) = r[7] else { panic!() };
    assert!(p < 0.05, "{p}");
    assert!(
        build(
            "nope",
            "forward",
            &labels(),
            &Inputs {
                episodes: &eps,
                curves: &[],
                tilts: &BTreeMap::new(),
                factors: &BTreeMap::new(),
                full: None,
                tilt_pairs: &[],
                amp_rewards: &BTreeMap::new(),
                traversals: &[],
            }
        )
        .is_none()
    );
}

fn inputs<'a>(eps: &'a [StudyEpisode], full: Option<&'a str>) -> Inputs<'a> {
    static NONE: std::sync::LazyLock<BTreeMap<String, f64>> =
        std::sync::LazyLock::new(BTreeMap::new);
    static NO_FACTORS: std::sync::LazyLock<BTreeMap<String, (bool, bool)>> =
        std::sync::LazyLock::new(BTreeMap::new);
    static NO_AMP: BTreeMap<String, AmpReward> = BTreeMap::new();
    Inputs {
        episodes: eps,
        curves: &[],
        tilts: &NONE,
        factors: &NO_FACTORS,
        full,
        tilt_pairs: &[],
        amp_rewards: &NO_AMP,
        traversals: &[],
    }
}

#[test]
fn cot_vs_baseline_bootstraps_the_episode_differences_paired_by_seed_and_episode() {
    let mut eps = Vec::new();
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for seed in [1, 2] {
        for i in 0..6 {
            let base = 0.60 + 0.01 * i as f64 + 0.003 * seed as f64;
            let new = base - 0.04 + 0.005 * ((i * 7 + seed as i64) % 3) as f64;
            eps.push(ep("flat", seed, 1.0, i, base, false));
            eps.push(ep("pdw", seed, 1.0, i, new, false));
            a.push(new);
            b.push(base);
        }
    }
    // An episode only one condition has is not paired.
    eps.push(ep("pdw", 3, 1.0, 0, 0.1, false));
    let t = build("cot_vs_baseline", "forward", &labels(), &inputs(&eps, None)).unwrap();
    let settings = bootstrap::Settings {
        method: bootstrap::Method::Bca,
        resamples: EPISODE_RESAMPLES,
        confidence: 0.95,
        seed: 0,
    };
    let want = bootstrap::paired_difference(&a, &b, &settings).unwrap();
    let r = &t.rows[0];
    assert_eq!(r[9], Cell::Number(want.low), "{r:?}");
    assert_eq!(r[10], Cell::Number(want.high));
    assert!(want.low < want.estimate && want.estimate < want.high && want.high < 0.0);
    assert!(t.data_csv().starts_with(
        "condition,speed,pairs,baseline_cot_mean,baseline_cot_sd,cot_mean,cot_sd,\
         reduction_pct,t,p,significance,diff_ci_low,diff_ci_high\n"
    ));
}

#[test]
fn appd1_stars_the_paired_test_and_appends_the_full_methods_reduction() {
    let three = [
        ("flat", "Flat (baseline)"),
        ("vb", "Flat + VB"),
        ("pdw", "Slope + VB + PW"),
    ];
    let labels: Vec<(String, String)> = three
        .iter()
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect();
    let mut eps = Vec::new();
    // Per seed (1, 2, 3): the full method is clearly lower at 1.0 m/s,
    // VB is not different; at 2.0 m/s only the baseline and VB exist.
    for (seed, base, vb, full) in [
        (1, 0.60, 0.61, 0.50),
        (2, 0.62, 0.60, 0.53),
        (3, 0.58, 0.59, 0.49),
    ] {
        eps.push(ep("flat", seed, 1.0, 0, base, false));
        eps.push(ep("vb", seed, 1.0, 0, vb, false));
        eps.push(ep("pdw", seed, 1.0, 0, full, false));
        eps.push(ep("flat", seed, 2.0, 0, base + 0.1, false));
        eps.push(ep("vb", seed, 2.0, 0, vb + 0.1, false));
    }
    let t = build("appd1", "forward", &labels, &inputs(&eps, Some("pdw"))).unwrap();
    let p_full = ttest::paired(
        &[0.50, 0.53, 0.49],
        &[0.60, 0.62, 0.58],
        Alternative::TwoSided,
        0.95,
    )
    .unwrap()
    .p;
    assert!(p_full < 0.01 && p_full > 0.001, "{p_full}");
    // Columns: condition, cot_1.0, p_1.0, change_1.0, cot_2.0, p_2.0, change_2.0.
    let Cell::Marked { mark, .. } = &t.rows[2][1] else {
        panic!("{:?}", t.rows[2])
    };
    assert_eq!(mark, "**");
    assert_eq!(t.rows[2][2], Cell::Number(p_full));
    // The baseline is not tested against itself; VB is not significant.
    assert_eq!(t.rows[0][2], Cell::Missing);
    let Cell::Marked { mark, .. } = &t.rows[1][1] else {
        panic!()
    };
    assert_eq!(mark, "");
    assert_eq!(t.rows[2][4], Cell::Missing);
    // The summary row: 100 (0.5067 − 0.6) / 0.6 at 1.0 m/s, none at 2.0;
    // in its own column, and printed under the CoT column by LaTeX only.
    let Cell::Percent(change) = t.rows[3][3] else {
        panic!("{:?}", t.rows[3])
    };
    assert!(
        (change - 100.0 * (1.52 / 3.0 - 0.6) / 0.6).abs() < 1e-9,
        "{change}"
    );
    assert_eq!(
        t.rows[3][1],
        Cell::LatexOnly(Box::new(Cell::Percent(change)))
    );
    assert_eq!(t.rows[3][4], Cell::Missing);
    assert_eq!(t.rows[3][6], Cell::Missing);
    let csv = t.data_csv();
    assert!(
        csv.lines()
            .nth(4)
            .unwrap()
            .starts_with("Full vs. baseline,,,,-15.556,"),
        "{csv}"
    );
    let tex = t.to_latex();
    assert!(
        tex.contains("\\textbf{Slope + VB + PW} & $\\mathbf{0.5067}^{**}$ & --"),
        "{tex}"
    );
    assert!(
        tex.contains("\\textit{Full vs.\\ baseline} & \\textit{$-15.6\\%$}"),
        "{tex}"
    );
    assert!(tex.contains("Condition & 1.0~m/s & 2.0~m/s \\\\"), "{tex}");
    assert!(tex.contains("\\multicolumn{3}{l}"), "{tex}");
    // Without a full method there is no summary row and no bold label.
    let t = build("appd1", "forward", &labels, &inputs(&eps, None)).unwrap();
    assert_eq!(t.rows.len(), 3);
    assert!(!t.to_latex().contains("textbf{Slope"));

    let t = build("appd2", "forward", &labels, &inputs(&eps, Some("pdw"))).unwrap();
    let tex = t.to_latex();
    // ep() splits CoT 60/40 into CoT⁺/CoT⁻; the s.d. is on the next line;
    // at 2.0 m/s the two conditions tie, so neither is bold.
    assert!(
        tex.contains(
            "Flat (baseline) & $0.3600$ & $0.2400$ & $0.4200$ & $0.2800$ \\\\\n & ${\\pm}0.0120$"
        ),
        "{tex}"
    );
    assert!(
        tex.contains("\\textbf{Slope + VB + PW} & $\\mathbf{0.3040}$ & $0.2027$ & -- & --"),
        "{tex}"
    );
    assert!(
        t.data_csv()
            .starts_with("condition,cot_pos_1.0_mean,cot_pos_1.0_sd,cot_neg_1.0_mean")
    );
}

#[test]
fn permanent_tilt_reports_relative_changes_against_the_first_condition() {
    let labels = vec![
        ("no-tilt".to_string(), "No tilt".to_string()),
        ("perm".to_string(), "Permanent 5° tilt".to_string()),
    ];
    let mut eps = Vec::new();
    for seed in [1, 2] {
        eps.push(ep("no-tilt", seed, 1.0, 0, 0.44, false));
        let mut e = ep("perm", seed, 1.0, 0, 0.44 * 1.031, false);
        e.row.record.metrics.tracking_error = 0.18;
        e.row.record.metrics.gait_symmetry = Some(0.81);
        eps.push(e);
    }
    let t = build("permanent_tilt", "pt", &labels, &inputs(&eps, None)).unwrap();
    assert_eq!(t.rows.len(), 1);
    let r = &t.rows[0];
    assert_eq!(r[1], Cell::Text("Permanent 5° tilt".into()));
    let pct = |c: &Cell| match c {
        Cell::Percent(x) => *x,
        other => panic!("{other:?}"),
    };
    assert!((pct(&r[4]) - 3.1).abs() < 1e-9, "{r:?}");
    assert!((pct(&r[5]) - 80.0).abs() < 1e-9);
    assert!((pct(&r[6]) + 10.0).abs() < 1e-9);
    let tex = t.to_latex();
    assert!(
        tex.contains(
            "1.0 & Permanent 5$^{\\circ}$ tilt & 0.4400 & 0.4536 & $+3.1\\%$ & $+80.0\\%$ & $-10.0\\%$"
        ),
        "{tex}"
    );
}

#[test]
fn apparch_averages_the_random_command_episodes_per_seed() {
    let labels = vec![
        ("baseline-mlp".to_string(), "Baseline, MLP".to_string()),
        ("ours-mlp".to_string(), "Ours, MLP".to_string()),
    ];
    let mut eps = Vec::new();
    // Seed 1: CoT 0.6 and 0.7 (0.65), one of two stuck; seed 2: 0.55, none stuck.
    for (cond, seed, i, cot, stuck) in [
        ("baseline-mlp", 1, 0, 0.6, true),
        ("baseline-mlp", 1, 1, 0.7, false),
        ("baseline-mlp", 2, 0, 0.55, false),
        ("ours-mlp", 1, 0, 0.5, false),
    ] {
        let mut e = ep(cond, seed, 0.0, i, cot, false);
        e.row.protocol = OMNI_RANDOM.into();
        e.row.record.metrics.stuck = Some(stuck);
        eps.push(e);
    }
    // Fixed-speed episodes are not part of it.
    eps.push(ep("ours-mlp", 1, 1.0, 0, 9.0, false));
    let t = build("apparch", "arch", &labels, &inputs(&eps, None)).unwrap();
    let Cell::MeanSd(cot) = t.rows[0][2] else {
        panic!("{:?}", t.rows[0])
    };
    assert!(
        (cot.mean - 0.6).abs() < 1e-12 && (cot.sd - 0.005f64.sqrt()).abs() < 1e-12,
        "{cot:?}"
    );
    let Cell::MeanSd(stuck) = t.rows[0][4] else {
        panic!()
    };
    assert!((stuck.mean - 0.25).abs() < 1e-12);
    assert_eq!(t.rows[1][1], Cell::Count(1));
    let Cell::MeanSd(cot) = t.rows[1][2] else {
        panic!()
    };
    assert_eq!(cot.mean, 0.5);
    assert!(
        t.to_latex()
            .contains("\\multicolumn{5}{l}{\\footnotesize CoT is the raw")
    );
}

#[test]
fn sim2real_places_the_four_conditions_and_reports_the_curriculums_reduction() {
    let labels: Vec<(String, String)> = [
        ("baseline", "Baseline"),
        ("ours", "Ours"),
        ("baseline-amp", "Baseline + AMP"),
        ("ours-amp", "Ours + AMP"),
    ]
    .iter()
    .map(|(a, b)| (a.to_string(), b.to_string()))
    .collect();
    let factors: BTreeMap<String, (bool, bool)> = [
        ("baseline", (false, false)),
        ("ours", (true, false)),
        ("baseline-amp", (false, true)),
        ("ours-amp", (true, true)),
    ]
    .iter()
    .map(|(k, v)| (k.to_string(), *v))
    .collect();
    let mut eps = Vec::new();
    for (cond, random, forward) in [
        ("baseline", 0.60, 0.59),
        ("ours", 0.58, 0.56),
        ("baseline-amp", 0.56, 0.54),
        ("ours-amp", 0.48, 0.49),
    ] {
        for seed in [1, 2] {
            let jitter = 0.01 * seed as f64;
            let mut e = ep(cond, seed, 0.0, 0, random + jitter, false);
            e.row.protocol = OMNI_RANDOM.into();
            eps.push(e);
            let mut e = ep(cond, seed, 1.0, 0, forward + jitter, false);
            e.row.protocol = FORWARD_PHASE.into();
            eps.push(e);
        }
    }
    let none = BTreeMap::new();
    let t = build(
        "sim2real",
        "omni",
        &labels,
        &Inputs {
            episodes: &eps,
            curves: &[],
            tilts: &none,
            factors: &factors,
            full: None,
            tilt_pairs: &[],
            amp_rewards: &BTreeMap::new(),
            traversals: &[],
        },
    )
    .unwrap();
    assert_eq!(t.rows.len(), 6);
    assert_eq!(t.rows[3][0], Cell::Text("Baseline + AMP".into()));
    let Cell::MeanSd(c) = t.rows[4][1] else {
        panic!("{:?}", t.rows[4])
    };
    assert!((c.mean - 0.495).abs() < 1e-12);
    // Δ = 100 (Baseline − Ours) / Baseline of the means: (0.615 − 0.595) / 0.615.
    let Cell::Percent(d) = t.rows[2][1] else {
        panic!("{:?}", t.rows[2])
    };
    assert!((d - 100.0 * 0.02 / 0.615).abs() < 1e-9, "{d}");
    let tex = t.to_latex();
    assert!(tex.contains("\\textit{$+3.3\\%$}"), "{tex}");
    assert!(tex.contains("\\hline\nBaseline + AMP"), "{tex}");
    assert!(
        tex.contains("Ours + AMP & $\\mathbf{0.495{\\pm}0.007}$"),
        "{tex}"
    );
}

#[test]
fn the_papers_table_names_resolve_to_ours() {
    let ours = |n: &str| resolve(n).map(|t| t.name);
    assert_eq!(ours("appf1"), Some("omni_direction"));
    assert_eq!(ours("appf2"), Some("omni_direction"));
    assert_eq!(ours("omni"), Some("omni_forward"));
    assert_eq!(ours("appjoint2"), Some("joint_phase"));
    assert_eq!(ours("appd1"), Some("appd1"));
    assert_eq!(ours("nope"), None);
    // Names are unique, ours and the paper's together, and each builds.
    let mut names = std::collections::BTreeSet::new();
    for t in TABLES {
        for name in std::iter::once(&t.name).chain(t.paper_names) {
            assert!(names.insert(*name), "{name} twice");
            assert_eq!(resolve(name).map(|d| d.name), Some(t.name));
            assert!(
                build(name, "s", &labels(), &inputs(&[], None)).is_some(),
                "{name}"
            );
        }
    }
}

#[test]
fn emergence_tables_report_crossings_and_paired_ratios() {
    // 30 updates (window 1); the baseline reaches ≥ 5 steps in all episodes
    // at update 20 (seed 1) and 24 (seed 2), the band condition at 5 and 6.
    let curve = |at: u64| Curve {
        updates: (1..=30).collect(),
        step_events: (1..=30)
            .map(|u| Some(if u >= at { 60.0 } else { 1.0 }))
            .collect(),
        fraction_five_steps: (1..=30)
            .map(|u| Some(if u >= at { 1.0 } else { 0.0 }))
            .collect(),
    };
    let curves = vec![
        ("flat".to_string(), 1, 30, curve(20)),
        ("flat".to_string(), 2, 30, curve(24)),
        ("pdw".to_string(), 1, 30, curve(5)),
        ("pdw".to_string(), 2, 30, curve(6)),
    ];
    let inputs = Inputs {
        episodes: &[],
        curves: &curves,
        tilts: &BTreeMap::new(),
        factors: &BTreeMap::new(),
        full: None,
        tilt_pairs: &[],
        amp_rewards: &BTreeMap::new(),
        traversals: &[],
    };
    let t = build("emergence", "forward", &labels(), &inputs).unwrap();
    assert_eq!(t.rows.len(), 2);
    let Cell::MeanSd(first) = &t.rows[0][3] else {
        panic!("{:?}", t.rows[0])
    };
    assert_eq!(first.mean, 22.0);
    assert_eq!(t.rows[0][4], Cell::Count(2));
    let r = build("emergence_vs_baseline", "forward", &labels(), &inputs).unwrap();
    assert_eq!(r.rows.len(), 3, "one row per criterion");
    let Cell::MeanSd(ratio) = &r.rows[0][3] else {
        panic!()
    };
    assert!((ratio.mean - (20.0 / 5.0 + 24.0 / 6.0) / 2.0).abs() < 1e-12);
    // The tilt pair (flat, pdw) is the same comparison by name; a pair
    // naming an absent condition gives no rows.
    let pairs = [
        ("flat".to_string(), "pdw".to_string()),
        ("flat".to_string(), "missing".to_string()),
    ];
    let tilt = build(
        "emergence_tilt",
        "forward",
        &labels(),
        &Inputs {
            tilt_pairs: &pairs,
            amp_rewards: &BTreeMap::new(),
            traversals: &[],
            ..inputs
        },
    )
    .unwrap();
    assert_eq!(tilt.rows.len(), 3);
    assert_eq!(tilt.rows[0][3], r.rows[0][3]);
    assert!(matches!(&tilt.rows[0][0], Cell::Text(t) if t.contains(" vs. ")));
}

#[test]
fn speed_matched_cot_uses_the_common_speed_bins() {
    // Realised speeds: flat 0.52, 0.58, 1.02; pdw 0.50, 0.56, 1.45. The
    // common range is [0.52, 1.02]; only its first 0.1 m/s bin holds
    // episodes of both, so each condition is compared there alone:
    // flat (0.60 + 0.62) / 2, pdw 0.50.
    let mut eps = Vec::new();
    for seed in [1, 2] {
        for (i, (cond, v, cot)) in [
            ("flat", 0.52, 0.60),
            ("flat", 0.58, 0.62),
            ("flat", 1.02, 0.80),
            ("pdw", 0.50, 0.40),
            ("pdw", 0.56, 0.50),
            ("pdw", 1.45, 0.90),
        ]
        .into_iter()
        .enumerate()
        {
            let mut e = ep(cond, seed, 1.0, i as i64, cot, false);
            e.row.record.summary.mean_speed = v;
            eps.push(e);
        }
    }
    let inputs = Inputs {
        episodes: &eps,
        curves: &[],
        tilts: &BTreeMap::new(),
        factors: &BTreeMap::new(),
        full: None,
        tilt_pairs: &[],
        amp_rewards: &BTreeMap::new(),
        traversals: &[],
    };
    let t = build("speed_matched", "forward", &labels(), &inputs).unwrap();
    assert_eq!(t.rows.len(), 2, "{t:?}");
    let cot = |r: &Vec<Cell>| match &r[5] {
        Cell::MeanSd(m) => m.mean,
        other => panic!("{other:?}"),
    };
    assert!((cot(&t.rows[0]) - 0.61).abs() < 1e-12, "{:?}", t.rows[0]);
    assert!((cot(&t.rows[1]) - 0.50).abs() < 1e-12, "{:?}", t.rows[1]);
    assert_eq!(t.rows[0][4], Cell::Count(1));
}

fn record(condition: &str, seed: u64, protocol: &str, record: serde_json::Value) -> StudyEpisode {
    StudyEpisode {
        condition: condition.into(),
        seed,
        row: EpisodeRow {
            protocol: protocol.into(),
            speed: 1.0,
            episode: 0,
            record: typed(record),
        },
    }
}

#[test]
fn tilt_sweep_compares_work_per_metre_with_the_5_degree_condition() {
    let w = |wp: f64, w: f64, fell: bool| json!({"work_pos_per_m": wp, "work_per_m": w, "terminated": fell});
    let eps = vec![
        record("flat", 1, FIXED_SPEED, w(110.0, 150.0, false)),
        record("flat", 2, FIXED_SPEED, w(110.0, 160.0, false)),
        record("pdw", 1, FIXED_SPEED, w(100.0, 140.0, false)),
        // Seed 2 of the 5° condition falls in every episode: failed.
        record("pdw", 2, FIXED_SPEED, w(100.0, 140.0, true)),
    ];
    let tilts = BTreeMap::from([("flat".to_string(), 0.0), ("pdw".to_string(), 5.0)]);
    let t = build(
        "tilt_sweep",
        "sweep",
        &labels(),
        &Inputs {
            episodes: &eps,
            curves: &[],
            tilts: &tilts,
            factors: &BTreeMap::new(),
            full: None,
            tilt_pairs: &[],
            amp_rewards: &BTreeMap::new(),
            traversals: &[],
        },
    )
    .unwrap();
    assert_eq!(t.rows.len(), 2);
    // (155 − 140) / 140 = +10.71 %.
    let Cell::Number(vs) = t.rows[0][5] else {
        panic!("{:?}", t.rows[0])
    };
    assert!((vs - 100.0 * 15.0 / 140.0).abs() < 1e-9, "{vs}");
    assert_eq!(t.rows[1][5], Cell::Missing);
    assert_eq!(t.rows[1][7], Cell::Text("1/2".into()));
    assert!(
        t.data_csv()
            .starts_with("condition,theta_init,seeds,work_pos_per_m_mean")
    );
}

#[test]
fn joint_phase_and_work_share_tables_have_a_row_per_condition() {
    use locomotion::stride::{BIN_WIDTH, PHASE_POINTS, PhaseBins, SPEED_RANGE, Stride};
    let rec = |ankle_peak: f64| {
        let mut ankle = vec![0.0; PHASE_POINTS];
        ankle[60] = ankle_peak;
        let mut bins = PhaseBins::default();
        bins.add(&Stride {
            duration: 0.4,
            toe_off: 0.65,
            mean_speed: SPEED_RANGE[0] + 3.5 * BIN_WIDTH,
            power: [ankle, vec![-0.5; PHASE_POINTS], vec![1.0; PHASE_POINTS]],
        });
        json!({"phase": bins, "mean_speed": 0.85, "group_work_shares": [10.0, 30.0, 60.0]})
    };
    // Each run walks at 0.8 and 1.2 m/s, so the shares have a common
    // speed range; its strides all fall in the 0.8–0.9 m/s bin.
    let mut eps = Vec::new();
    for (c, seed, peak) in [
        ("flat", 1, 0.2),
        ("flat", 2, 0.4),
        ("pdw", 1, 0.6),
        ("pdw", 2, 0.6),
    ] {
        for v in [0.8, 1.2] {
            let mut r = rec(peak);
            r["mean_speed"] = json!(v);
            eps.push(record(c, seed, FORWARD_PHASE, r));
        }
    }
    let inputs = Inputs {
        episodes: &eps,
        curves: &[],
        tilts: &BTreeMap::new(),
        factors: &BTreeMap::new(),
        full: None,
        tilt_pairs: &[],
        amp_rewards: &BTreeMap::new(),
        traversals: &[],
    };
    let t = build("joint_phase", "omni", &labels(), &inputs).unwrap();
    assert_eq!(t.rows.len(), 2);
    let Cell::MeanSd(peak) = t.rows[0][2] else {
        panic!("{:?}", t.rows[0])
    };
    assert!((peak.mean - 0.3).abs() < 1e-12 && (peak.sd - 0.02f64.sqrt()).abs() < 1e-12);
    let Cell::MeanSd(phase) = t.rows[1][3] else {
        panic!()
    };
    assert_eq!((phase.mean, phase.sd), (60.0, 0.0));
    // Net hip work: 1 W/kg over a 0.4 s stride.
    let Cell::MeanSd(hip) = t.rows[0][8] else {
        panic!()
    };
    assert!((hip.mean - 0.4).abs() < 1e-12);
    assert!(t.caption.contains("0.8–0.9 m/s"), "{}", t.caption);
    let w = build("work_share", "omni", &labels(), &inputs).unwrap();
    assert_eq!(w.rows.len(), 3, "two conditions and the human reference");
    let Cell::MeanSd(knee) = w.rows[1][2] else {
        panic!()
    };
    assert!((knee.mean - 30.0).abs() < 1e-12);
}

#[test]
fn omni_direction_bins_cot_by_commanded_direction_and_pools_all_moving() {
    let rec = |dir: Option<&str>, cot: f64| json!({"direction": dir, "cot": cot});
    let mut eps = Vec::new();
    for (c, seed, scale) in [
        ("flat", 1, 1.0),
        ("flat", 2, 1.1),
        ("pdw", 1, 0.9),
        ("pdw", 2, 0.99),
    ] {
        eps.push(record(
            c,
            seed,
            OMNI_RANDOM,
            rec(Some("forward"), 0.5 * scale),
        ));
        eps.push(record(
            c,
            seed,
            OMNI_RANDOM,
            rec(Some("forward"), 0.7 * scale),
        ));
        eps.push(record(
            c,
            seed,
            OMNI_RANDOM,
            rec(Some("lateral"), 0.8 * scale),
        ));
        // Spin/stand (no bin) and other protocols stay out.
        eps.push(record(c, seed, OMNI_RANDOM, rec(None, 9.0)));
        eps.push(record(c, seed, FIXED_SPEED, rec(Some("forward"), 9.0)));
    }
    let t = build(
        "omni_direction",
        "omni",
        &labels(),
        &Inputs {
            episodes: &eps,
            curves: &[],
            tilts: &BTreeMap::new(),
            factors: &BTreeMap::new(),
            full: None,
            tilt_pairs: &[],
            amp_rewards: &BTreeMap::new(),
            traversals: &[],
        },
    )
    .unwrap();
    let bins: Vec<String> = t
        .rows
        .iter()
        .map(|r| match &r[0] {
            Cell::Text(b) => b.clone(),
            _ => String::new(),
        })
        .collect();
    assert_eq!(
        bins,
        [
            "forward",
            "forward",
            "lateral",
            "lateral",
            "all_moving",
            "all_moving"
        ]
    );
    // Forward, flat: seeds 0.6 and 0.66; pdw is 10 % lower in both seeds.
    assert_eq!(
        (&t.rows[0][2], &t.rows[0][3]),
        (&Cell::Count(2), &Cell::Count(2))
    );
    let Cell::MeanSd(c) = t.rows[0][4] else {
        panic!()
    };
    assert!((c.mean - 0.63).abs() < 1e-12);
    let Cell::Number(red) = t.rows[1][5] else {
        panic!("{:?}", t.rows[1])
    };
    assert!((red - 10.0).abs() < 1e-9, "{red}");
    // All moving pools the three binned episodes of each seed.
    assert_eq!(t.rows[4][3], Cell::Count(3));
}

/// Condition labels and 2 × 2 factors, as `build` takes them.
type Design = (Vec<(String, String)>, BTreeMap<String, (bool, bool)>);

/// The 2 × 2 design's labels and factors (curriculum, AMP).
fn two_by_two() -> Design {
    let cells = [
        ("base", "Baseline", (false, false)),
        ("ours", "Ours", (true, false)),
        ("base-amp", "Baseline + AMP", (false, true)),
        ("ours-amp", "Ours + AMP", (true, true)),
    ];
    (
        cells
            .iter()
            .map(|(id, l, _)| (id.to_string(), l.to_string()))
            .collect(),
        cells
            .iter()
            .map(|(id, _, f)| (id.to_string(), *f))
            .collect(),
    )
}

/// Lines trimmed and their runs of spaces collapsed: the paper aligns
/// its columns by hand.
fn normalised(tex: &str) -> Vec<String> {
    tex.lines()
        .map(|l| l.split_whitespace().collect::<Vec<_>>().join(" "))
        .filter(|l| !l.is_empty())
        .collect()
}

#[test]
fn table_hardware_reproduces_the_papers_tabular_from_its_numbers() {
    use locomotion::hardware::Recovery;
    use locomotion::task::{COT_MASS, G};
    let (_, factors) = two_by_two();
    // The paper's cells: Baseline's CoT, ΔCoT and ΔCoT⁺ as it prints
    // them (Ours follows), the traversals per side (n = 2–6), and the
    // spread of the traversals about the cell's value: wide where the
    // paper's text calls the difference within the trial-to-trial
    // spread, narrow in the four cells it sets in bold.
    let cells = [
        ("base", "ours", "forward", 0.581, 4.5, 4.1, (2, 3), 0.1),
        ("base", "ours", "backward", 0.614, -1.3, -2.1, (3, 3), 0.1),
        ("base", "ours", "lateral", 0.587, 0.4, -1.9, (4, 3), 0.1),
        (
            "base-amp",
            "ours-amp",
            "forward",
            0.521,
            16.3,
            22.3,
            (3, 3),
            0.005,
        ),
        (
            "base-amp",
            "ours-amp",
            "backward",
            0.499,
            0.1,
            3.0,
            (3, 4),
            0.1,
        ),
        (
            "base-amp",
            "ours-amp",
            "lateral",
            0.489,
            17.0,
            13.1,
            (5, 6),
            0.005,
        ),
    ];
    let mut traversals = Vec::new();
    for (base, ours, direction, b, d, d_pos, (nb, no), spread) in cells {
        let o = b * (1.0 - d / 100.0);
        let (bp, op) = (0.6 * b, 0.6 * b * (1.0 - d_pos / 100.0));
        for (condition, cot, cot_pos, n) in [(base, b, bp, nb), (ours, o, op, no)] {
            for k in 0..n {
                // Symmetric about the value, so that the pooled CoT is it.
                let f = 1.0 + spread * (k as f64 - (n - 1) as f64 / 2.0);
                let mgd = COT_MASS * G * 10.0;
                traversals.push(protocol::TraversalRow {
                    condition: condition.into(),
                    direction: direction.into(),
                    name: format!("{condition}-{direction}-{k}"),
                    recovery: Recovery {
                        distance: 10.0,
                        work_pos: cot_pos * f * mgd,
                        work_neg: (cot - cot_pos) * f * mgd,
                        cot: Some(cot * f),
                        cot_pos: Some(cot_pos * f),
                        ..Recovery::default()
                    },
                });
            }
        }
    }
    let inputs = Inputs {
        factors: &factors,
        traversals: &traversals,
        ..inputs(&[], None)
    };
    let t = hardware("hw", &inputs);
    let tex = t.to_latex();
    let a = tex.find("\\begin{tabular}").unwrap();
    let z = tex.find("\\end{tabular}").unwrap() + "\\end{tabular}".len();
    let golden = include_str!("../../../tests/golden/hardware_tabular.tex");
    assert_eq!(normalised(&tex[a..z]), normalised(golden), "{tex}");
    // The CSV keeps counts, metres and the p-values behind the bold.
    let csv = t.data_csv();
    let header = csv.lines().next().unwrap();
    assert!(header.ends_with(",p_cot,p_cot_pos"), "{header}");
    let row: Vec<&str> = csv.lines().nth(6).unwrap().split(',').collect();
    assert_eq!(&row[..2], ["Yes", "Lateral"], "{csv}");
    assert_eq!(&row[6..8], ["5", "6"], "{csv}");
    assert!(row[10].parse::<f64>().unwrap() < HARDWARE_BOLD_P, "{csv}");
    let no_forward: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    assert!(no_forward[10].parse::<f64>().unwrap() > 0.5, "{csv}");
}

#[test]
fn factorial_places_conditions_by_their_factors_and_decomposes_per_seed() {
    let (labels, factors) = two_by_two();
    // Per seed the baseline CoT, then −4 % (curriculum), −10 % (AMP) and
    // −17 % (both): additive −14 %, interaction −3 %, in every seed.
    let mut eps = Vec::new();
    for (seed, base) in [(1, 0.60), (2, 0.55), (3, 0.65)] {
        for (c, f) in [
            ("base", 1.0),
            ("ours", 0.96),
            ("base-amp", 0.90),
            ("ours-amp", 0.83),
        ] {
            for v in [0.8, 1.2] {
                let r = json!({"cot": base * f, "mean_speed": v, "tracking_error": 0.1, "stuck": false});
                eps.push(record(c, seed, FORWARD_PHASE, r));
            }
        }
    }
    let inputs = Inputs {
        episodes: &eps,
        curves: &[],
        tilts: &BTreeMap::new(),
        factors: &factors,
        full: None,
        tilt_pairs: &[],
        amp_rewards: &BTreeMap::new(),
        traversals: &[],
    };
    let t = build("factorial", "omni", &labels, &inputs).unwrap();
    let expect = [-4.0, -10.0, -17.0, -14.0, -3.0];
    for (row, want) in t.rows.iter().zip(expect) {
        for col in [1, 2] {
            let Cell::MeanSd(m) = row[col] else {
                panic!("{row:?}")
            };
            assert!((m.mean - want).abs() < 1e-9 && m.sd < 1e-9, "{row:?}");
        }
    }
    assert!(t.caption.contains("over 3 seeds"), "{}", t.caption);
    let o = build("omni_forward", "omni", &labels, &inputs).unwrap();
    assert_eq!(o.rows.len(), 4);
    let Cell::MeanSd(stuck) = o.rows[0][3] else {
        panic!()
    };
    assert_eq!((stuck.mean, stuck.sd), (0.0, 0.0));
}

/// Table omni, Table factorial, the work shares and sim2real's forward
/// column read the forward-class episodes of the omnidirectional
/// protocol (Sec. IV-D); the forward-only protocol's episodes and the
/// other classes, here each with the opposite effect, would give other
/// numbers.
#[test]
fn omni_tables_read_the_forward_class_of_the_random_commands() {
    let (labels, factors) = two_by_two();
    let mut eps = Vec::new();
    for (seed, base) in [(1, 0.60), (2, 0.55), (3, 0.65)] {
        for (c, f, shares) in [
            ("base", 1.0, [10.0, 30.0, 60.0]),
            ("ours", 0.96, [10.0, 30.0, 60.0]),
            ("base-amp", 0.90, [20.0, 20.0, 60.0]),
            ("ours-amp", 0.83, [20.0, 20.0, 60.0]),
        ] {
            for v in [0.8, 1.2] {
                let forward = json!({"cot": base * f, "mean_speed": v, "direction": "forward",
                    "stuck": c == "base-amp", "group_work_shares": shares});
                eps.push(record(c, seed, OMNI_RANDOM, forward));
                let lateral = json!({"cot": base / f, "mean_speed": v, "direction": "lateral",
                    "stuck": false, "group_work_shares": [50.0, 25.0, 25.0]});
                eps.push(record(c, seed, OMNI_RANDOM, lateral));
                let phase = json!({"cot": base * (2.0 - f), "mean_speed": v, "stuck": false,
                    "group_work_shares": [40.0, 40.0, 20.0]});
                eps.push(record(c, seed, FORWARD_PHASE, phase));
            }
        }
    }
    let amp = BTreeMap::from([
        ("base-amp".to_string(), AmpReward::Dt),
        ("ours-amp".to_string(), AmpReward::Dt),
    ]);
    let inputs = Inputs {
        episodes: &eps,
        curves: &[],
        tilts: &BTreeMap::new(),
        factors: &factors,
        full: None,
        tilt_pairs: &[],
        amp_rewards: &amp,
        traversals: &[],
    };
    let t = build("factorial", "omni", &labels, &inputs).unwrap();
    for (row, want) in t.rows.iter().zip([-4.0, -10.0, -17.0, -14.0, -3.0]) {
        for col in [1, 2] {
            let Cell::MeanSd(m) = row[col] else {
                panic!("{row:?}")
            };
            assert!((m.mean - want).abs() < 1e-9, "{row:?}");
        }
    }
    assert!(
        t.caption.contains("forward-class episodes"),
        "{}",
        t.caption
    );
    assert!(t.caption.contains("amp_reward = dt"), "{}", t.caption);
    let o = build("omni_forward", "omni", &labels, &inputs).unwrap();
    let cot = |r: usize| match o.rows[r][1] {
        Cell::MeanSd(m) => m.mean,
        ref other => panic!("{other:?}"),
    };
    assert!((cot(1) / cot(0) - 0.96).abs() < 1e-9, "{:?}", o.rows);
    let Cell::MeanSd(stuck) = o.rows[2][3] else {
        panic!()
    };
    assert_eq!(
        stuck.mean, 100.0,
        "only Baseline + AMP's forward episodes are stuck"
    );
    assert!(
        o.caption.contains("forward-class episodes"),
        "{}",
        o.caption
    );
    assert!(
        o.caption
            .contains("progressed along the commanded direction")
    );
    let w = build("work_share", "omni", &labels, &inputs).unwrap();
    let Cell::MeanSd(knee) = w.rows[2][2] else {
        panic!("{:?}", w.rows)
    };
    assert!((knee.mean - 20.0).abs() < 1e-9, "{:?}", w.rows);
    let f = Selection::forward_commands(&eps);
    assert_eq!(f, Selection::OmniForward);
    let sim = per_seed_mean(&eps, f, |r| r.metrics.cot);
    assert!((sim[&("ours".to_string(), 1)] - 0.60 * 0.96).abs() < 1e-12);
    // Without omnidirectional episodes (a forward study) the forward-only
    // protocol stands in, and the caption says so.
    let forward_only: Vec<StudyEpisode> = eps
        .iter()
        .filter(|e| e.row.protocol == FORWARD_PHASE)
        .cloned()
        .collect();
    let inputs = Inputs {
        episodes: &forward_only,
        amp_rewards: &BTreeMap::new(),
        traversals: &[],
        ..inputs
    };
    let t = build("factorial", "forward", &labels, &inputs).unwrap();
    let Cell::MeanSd(m) = t.rows[0][1] else {
        panic!("{:?}", t.rows)
    };
    assert!((m.mean - 4.0).abs() < 1e-9, "{m:?}");
    assert!(t.caption.contains("forward-only protocol"), "{}", t.caption);
    assert!(!t.caption.contains("AMP conditions"), "{}", t.caption);
}

#[test]
fn runs_lists_every_run_per_protocol_and_says_which_walk_like_the_papers() {
    // Seed 1 walks at 1.0 m/s (tracking 0.1 is not below 0.10: a second
    // seed with a better tracking error walks); seed 2 limps (symmetry
    // 0.6); the forward-only episodes of seed 1 make a row of their own.
    let rec = |tracking: f64, symmetry: f64, fell: bool| {
        typed(json!({
            "terminated": fell, "tracking_error": tracking, "mean_speed": 0.95,
            "cot": 0.5, "cot_pos": 0.3, "gait_symmetry": symmetry, "step_events": 40,
        }))
    };
    let row = |seed, protocol: &str, speed, i, record| StudyEpisode {
        condition: "flat".into(),
        seed,
        row: EpisodeRow {
            protocol: protocol.into(),
            speed,
            episode: i,
            record,
        },
    };
    let eps = vec![
        row(1, FIXED_SPEED, 1.0, 0, rec(0.08, 0.95, false)),
        row(1, FIXED_SPEED, 1.0, 1, rec(0.06, 0.93, false)),
        row(2, FIXED_SPEED, 1.0, 0, rec(0.05, 0.6, false)),
        row(1, FORWARD_PHASE, 0.8, 0, rec(0.2, 0.95, true)),
        row(1, PUSH_RECOVERY, 1.0, 0, rec(0.05, 0.95, false)),
        row(1, FIXED_SPEED, 1.0, 2, rec(0.07, 0.94, false)),
    ];
    let t = build("runs", "forward", &labels(), &inputs(&eps, None)).unwrap();
    assert_eq!(t.rows.len(), 3, "{:?}", t.rows);
    let (walker, phase, limper) = (&t.rows[0], &t.rows[1], &t.rows[2]);
    assert_eq!(walker[1], Cell::Count(1));
    assert_eq!(walker[2], Cell::Text("fixed speed".into()));
    assert_eq!(walker[3], Cell::Number(1.0));
    assert_eq!(walker[4], Cell::Count(3));
    let Cell::Number(tracking) = walker[6] else {
        panic!("{walker:?}")
    };
    assert!((tracking - 0.07).abs() < 1e-12);
    assert_eq!(walker[11], Cell::Number(40.0));
    assert_eq!(walker[12], Cell::Text("yes".into()));
    assert_eq!(phase[2], Cell::Text("forward-only".into()));
    assert_eq!(phase[3], Cell::Missing);
    assert_eq!(phase[5], Cell::Number(0.0));
    assert_eq!(phase[12], Cell::Text("no".into()));
    assert_eq!(limper[1], Cell::Count(2));
    assert_eq!(limper[12], Cell::Text("no".into()));
    // A study with no evaluation episodes yet (the dashboard asks while it
    // trains): the table, with no rows.
    assert!(
        build("runs", "forward", &labels(), &inputs(&[], None))
            .unwrap()
            .rows
            .is_empty()
    );
}

#[test]
fn convergence_compares_each_runs_cot_at_four_fifths_of_training_with_its_last() {
    // Flat seed 1: 0.50 at update 352, 0.49 at the end (−2 %: converged);
    // seed 2: 0.60, then 0.51 (−15 %: still learning); Slope + VB + PW seed
    // 1 was evaluated without the check (no earlier episodes).
    let ep = |condition: &str, seed, protocol: &str, speed, i, cot: f64, update| StudyEpisode {
        condition: String::from(condition),
        seed,
        row: EpisodeRow {
            protocol: protocol.into(),
            speed,
            episode: i,
            record: typed(json!({ "cot": cot, "checkpoint_update": update })),
        },
    };
    let mut eps = Vec::new();
    for (seed, then, last) in [
        (1, [0.49, 0.51], [0.48, 0.50]),
        (2, [0.60, 0.60], [0.51, 0.51]),
    ] {
        for i in 0..2 {
            eps.push(ep(
                "flat",
                seed,
                CONVERGENCE_PROTOCOL,
                1.0,
                i,
                then[i as usize],
                Some(352),
            ));
            eps.push(ep(
                "flat",
                seed,
                FIXED_SPEED,
                1.0,
                i,
                last[i as usize],
                None,
            ));
            // Other speeds are not the check's.
            eps.push(ep("flat", seed, FIXED_SPEED, 1.5, i, 9.0, None));
        }
    }
    eps.push(ep("pdw", 1, FIXED_SPEED, 1.0, 0, 0.4, None));
    let t = build("convergence", "forward", &labels(), &inputs(&eps, None)).unwrap();
    assert_eq!(t.rows.len(), 4, "{:?}", t.rows);
    let (converged, learning, flat, unchecked) = (&t.rows[0], &t.rows[1], &t.rows[2], &t.rows[3]);
    assert_eq!(converged[1], Cell::Count(1));
    assert_eq!(converged[2], Cell::Count(352));
    let num = |c: &Cell| match c {
        Cell::Number(x) => *x,
        other => panic!("{other:?}"),
    };
    assert!((num(&converged[3]) - 0.50).abs() < 1e-12);
    assert!((num(&converged[4]) - 0.49).abs() < 1e-12);
    assert!(
        (num(&converged[5]) - -2.0).abs() < 1e-9,
        "{:?}",
        converged[5]
    );
    assert_eq!(converged[6], Cell::Text("yes".into()));
    assert!((num(&learning[5]) - -15.0).abs() < 1e-9);
    assert_eq!(learning[6], Cell::Text("no".into()));
    // Flat's means and spreads across its two runs.
    assert_eq!(flat[0], Cell::Text("Flat (mean ± s.d.)".into()));
    let Cell::MeanSd(change) = flat[5] else {
        panic!("{flat:?}")
    };
    assert!((change.mean - -8.5).abs() < 1e-9, "{change:?}");
    let Cell::MeanSd(last) = flat[4] else {
        panic!("{flat:?}")
    };
    assert!((last.mean - 0.5).abs() < 1e-12, "{last:?}");
    // A run without the check: its final CoT, nothing to compare.
    assert_eq!(unchecked[0], Cell::Text("Slope + VB + PW".into()));
    assert_eq!(
        (&unchecked[2], &unchecked[3]),
        (&Cell::Missing, &Cell::Missing)
    );
    assert_eq!(unchecked[6], Cell::Missing);
    assert!(
        t.caption.contains("converged: 1 of the 2 runs with both"),
        "{}",
        t.caption
    );
    assert!(
        build("convergence", "forward", &labels(), &inputs(&[], None))
            .unwrap()
            .rows
            .is_empty()
    );
}

#[test]
fn work_shares_leave_out_a_run_that_never_walks_in_their_speed_range_and_name_it() {
    // Seed 2 of "pdw" stands (0.03 m/s): it populates no bin of 0.5–1.4
    // m/s, and without leaving it out no condition would have shares.
    let share = |condition: &str, seed: u64, speed: f64, i: i64| StudyEpisode {
        condition: condition.into(),
        seed,
        row: EpisodeRow {
            protocol: FORWARD_PHASE.into(),
            speed: 0.0,
            episode: i,
            record: typed(json!({
                "mean_speed": speed, "group_work_shares": [10.0, 30.0, 60.0],
            })),
        },
    };
    let mut eps = Vec::new();
    for (c, seed) in [("flat", 1), ("flat", 2), ("pdw", 1)] {
        eps.push(share(c, seed, 0.8, 0));
        eps.push(share(c, seed, 1.2, 1));
    }
    eps.push(share("pdw", 2, 0.03, 0));
    eps.push(share("pdw", 2, 0.04, 1));
    let t = build("work_share", "forward", &labels(), &inputs(&eps, None)).unwrap();
    // Both conditions and the human reference.
    assert_eq!(t.rows.len(), 3, "{:?}", t.rows);
    assert_eq!(t.rows[1][0], Cell::Text("Slope + VB + PW".into()));
    assert!(
        t.caption
            .ends_with("; left out, with no such episode in 0.5–1.4 m/s: Slope + VB + PW seed 2"),
        "{}",
        t.caption
    );
    // Every run in range: nothing left out, nothing said.
    let t = build("work_share", "forward", &labels(), &inputs(&eps[..6], None)).unwrap();
    assert_eq!(t.rows.len(), 3);
    assert!(!t.caption.contains("left out"), "{}", t.caption);
    assert!(!t.caption.contains("No comparison"), "{}", t.caption);
    // A seed whose episodes share no bin with the others' (0.55 against
    // 0.8 and 1.2 m/s: outside the range common to the conditions) leaves
    // no comparison, and the caption names it.
    let mut apart = eps[..6].to_vec();
    apart.push(share("pdw", 3, 0.55, 0));
    let t = build("work_share", "forward", &labels(), &inputs(&apart, None)).unwrap();
    assert_eq!(t.rows.len(), 1, "{:?}", t.rows);
    assert!(
        t.caption.contains(
            ". No comparison: bins: pdw seed 3 has no episode in the common realised-speed \
             range [0.800, 1.200] m/s"
        ),
        "{}",
        t.caption
    );
}
