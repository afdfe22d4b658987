//! Tests of the figures on constructed records.

use super::emergence::*;
use super::forward::*;
use super::hardware::*;
use super::joints::*;
use super::tilt::*;
use crate::results::figures::*;
use crate::results::records::*;
use crate::results::records::{FIXED_SPEED, FORWARD_PHASE};
use crate::results::reduce::*;
use crate::results::*;
use crate::store::StudyEpisode;
use analysis::emergence::Curve;
use locomotion::stride;
use locomotion::stride::PhaseBins;
use protocol::EpisodeRow;
use serde_json::{Value, json};
use std::collections::BTreeMap;

fn ep(condition: &str, seed: u64, protocol: &str, speed: f64, record: Value) -> StudyEpisode {
    StudyEpisode {
        condition: condition.into(),
        seed,
        row: EpisodeRow {
            protocol: protocol.into(),
            speed,
            episode: 0,
            record: typed(record),
        },
    }
}

fn labels() -> Vec<(String, String)> {
    vec![("a".into(), "Flat".into()), ("b".into(), "Slope".into())]
}

#[test]
fn cot_bars_average_episodes_per_seed_then_across_seeds() {
    let rec = |p: f64, n: f64| json!({"cot_pos": p, "cot_neg": n, "cot": p + n});
    let eps = vec![
        // Seed 1: episodes (0.2, 0.1) and (0.4, 0.1) → seed mean (0.3, 0.1).
        ep("a", 1, FIXED_SPEED, 1.0, rec(0.2, 0.1)),
        ep("a", 1, FIXED_SPEED, 1.0, rec(0.4, 0.1)),
        // Seed 2: (0.5, 0.3).
        ep("a", 2, FIXED_SPEED, 1.0, rec(0.5, 0.3)),
        ep("b", 1, FIXED_SPEED, 0.5, rec(0.1, 0.1)),
        // Another protocol is not part of the figure.
        ep("b", 1, FORWARD_PHASE, 0.0, rec(9.0, 9.0)),
    ];
    let bars = cot_decomp_data(&labels(), &eps);
    assert_eq!(bars.len(), 2);
    let a = &bars[0];
    assert_eq!((a.label.as_str(), a.speed), ("Flat", 1.0));
    assert!((a.pos.mean - 0.4).abs() < 1e-12 && (a.neg.mean - 0.2).abs() < 1e-12);
    assert!((a.total.mean - 0.6).abs() < 1e-12);
    // s.d. of the seed totals 0.4 and 0.8.
    assert!((a.total.sd - (0.08f64).sqrt()).abs() < 1e-12);
    assert_eq!(bars[1].total.sd, 0.0);
    let svg = draw_cot_decomp(&labels(), &bars).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("Flat") && svg.contains("Slope"));
    // Two stacked segments per bar plus the legend swatches.
    assert!(svg.matches("<rect").count() >= 2 * bars.len() + 2, "{svg}");
}

/// A label with a NUL, markup and an ampersand still gives an SVG that
/// an XML parser reads, with the markup as text.
#[test]
fn hostile_labels_draw_well_formed_svg() {
    let rec = json!({"cot_pos": 0.3, "cot_neg": 0.2, "cot": 0.5});
    let eps = vec![ep("a", 1, FIXED_SPEED, 1.0, rec)];
    let labels = vec![(
        "a".to_string(),
        "x\u{0}<script>alert(1)</script> & \r".to_string(),
    )];
    let none = BTreeMap::new();
    let inputs = Inputs {
        episodes: &eps,
        curves: &[],
        tilts: &none,
        factors: &BTreeMap::new(),
        full: None,
        tilt_pairs: &[],
        amp_rewards: &BTreeMap::new(),
        traversals: &[],
    };
    let svg = render("cot_decomp", &labels, &inputs).unwrap().unwrap();
    let doc = roxmltree::Document::parse(&svg).expect("well-formed SVG");
    assert!(
        doc.descendants().all(|n| n.tag_name().name() != "script"),
        "{svg}"
    );
    assert!(svg.contains("&lt;script&gt;"), "{svg}");
}

#[test]
fn emergence_is_mean_and_sd_over_seeds_of_smoothed_curves() {
    let curve = |scale: f64| Curve {
        updates: (0..10).collect(),
        step_events: (0..10).map(|u| Some(scale * u as f64)).collect(),
        fraction_five_steps: (0..10).map(|_| Some(0.5)).collect(),
    };
    // 10 updates → the scaled window is 1 (500 × 10 / 15000 rounds to 0, at least 1).
    let curves = vec![
        ("a".to_string(), 1, 10, curve(1.0)),
        ("a".to_string(), 2, 10, curve(3.0)),
    ];
    let s = emergence_data(&labels(), &curves);
    assert_eq!(s.len(), 2);
    assert_eq!(s[0].updates.len(), 10);
    assert!((s[0].steps[4].mean - 8.0).abs() < 1e-12);
    // Seeds 4 and 12: sample s.d. √((4² + 4²) / 1).
    assert!((s[0].steps[4].sd - 32f64.sqrt()).abs() < 1e-12);
    assert!(s[1].updates.is_empty());
    let svg = draw_emergence(&labels(), &s).unwrap();
    assert!(svg.contains("Flat") && svg.contains("<polygon"));
}

#[test]
fn tilt_points_carry_each_conditions_theta() {
    let eps = vec![
        ep(
            "a",
            1,
            FIXED_SPEED,
            1.0,
            json!({"work_pos_per_m": 100.0, "work_per_m": 150.0, "terminated": false}),
        ),
        ep(
            "b",
            1,
            FIXED_SPEED,
            1.0,
            json!({"work_pos_per_m": 90.0, "work_per_m": 140.0, "terminated": false}),
        ),
        // Seed 2 falls in one of its two episodes: survival 0.5, not failed.
        ep(
            "b",
            2,
            FIXED_SPEED,
            1.0,
            json!({"work_pos_per_m": 94.0, "work_per_m": 144.0, "terminated": false}),
        ),
        ep("b", 2, FIXED_SPEED, 1.0, json!({"terminated": true})),
    ];
    let tilts = BTreeMap::from([("a".to_string(), 0.0), ("b".to_string(), 5.0)]);
    let p = tilt_sweep_data(&labels(), &tilts, &eps);
    assert_eq!(p.len(), 2);
    assert_eq!((p[1].theta_deg, p[1].seeds), (5.0, 2));
    assert!((p[1].work_pos_per_m.mean - 92.0).abs() < 1e-12);
    assert!((p[1].survival.mean - 0.75).abs() < 1e-12 && p[1].failed == 0);
    let svg = draw_tilt_sweep(&p).unwrap();
    assert!(svg.contains("Slope") && svg.contains("<circle"));
}

fn phase_record(hip: f64, bin: usize) -> Value {
    let mut bins = PhaseBins::default();
    bins.add(&stride::Stride {
        duration: 0.5,
        toe_off: 0.6,
        mean_speed: stride::SPEED_RANGE[0] + stride::BIN_WIDTH * (bin as f64 + 0.5),
        power: [
            vec![0.1; stride::PHASE_POINTS],
            vec![-0.2; stride::PHASE_POINTS],
            vec![hip; stride::PHASE_POINTS],
        ],
    });
    json!({ "phase": bins, "mean_speed": 1.0, "group_work_shares": [10.0, 30.0, 60.0] })
}

#[test]
fn phase_power_is_speed_matched_over_bins_common_to_every_run() {
    let eps = vec![
        ep("a", 1, FORWARD_PHASE, 0.0, phase_record(1.0, 2)),
        ep("a", 1, FORWARD_PHASE, 0.0, phase_record(5.0, 4)), // bin 4: only seed 1 has it
        ep("a", 2, FORWARD_PHASE, 0.0, phase_record(3.0, 2)),
        ep("b", 1, FORWARD_PHASE, 0.0, phase_record(2.0, 2)),
    ];
    assert_eq!(common_bins(&pooled_phase_bins(&eps)), vec![2]);
    let s = joint_power_data(&labels(), &eps);
    assert_eq!((s[0].seeds, s[1].seeds), (2, 1));
    // Hip power in bin 2: seeds 1.0 and 3.0 → 2 ± √2.
    assert!((s[0].power[2][50].mean - 2.0).abs() < 1e-12);
    assert!((s[0].power[2][50].sd - 2f64.sqrt()).abs() < 1e-12);
    assert!((s[0].toe_off - 60.0).abs() < 1e-9);
    let svg = draw_joint_power(&labels(), &s).unwrap();
    assert!(
        svg.contains("Ankle pitch")
            && svg.contains("Slope")
            && svg.matches("<polygon").count() >= 6
    );
}

#[test]
fn work_shares_sum_to_100_and_end_with_the_human_reference() {
    let mut eps = Vec::new();
    for (c, seed) in [("a", 1), ("a", 2), ("b", 1)] {
        for v in [0.8, 1.2] {
            let mut r = phase_record(1.0, 2);
            r["mean_speed"] = json!(v);
            eps.push(ep(c, seed, FORWARD_PHASE, 0.0, r));
        }
    }
    let rows = work_share_data(&labels(), &eps);
    assert_eq!(rows.len(), 3);
    assert_eq!(rows[2], human_reference());
    for r in &rows {
        let total: f64 = r.shares.iter().map(|m| m.mean).sum();
        assert!((total - 100.0).abs() < 1e-9, "{r:?}");
    }
    assert!((rows[0].shares[0].mean - 10.0).abs() < 1e-12);
    let svg = draw_work_share(&rows).unwrap();
    assert!(svg.contains("Knee") && svg.contains("Human walking"));
}

#[test]
fn the_hardware_figure_draws_each_cell_s_two_gains() {
    use locomotion::hardware::Recovery;
    use protocol::TraversalRow;
    let factors: BTreeMap<String, (bool, bool)> = [
        ("baseline", (false, false)),
        ("ours", (true, false)),
        ("baseline-amp", (false, true)),
        ("ours-amp", (true, true)),
    ]
    .iter()
    .map(|(k, f)| (k.to_string(), *f))
    .collect();
    let t = |condition: &str, direction: &str, work_pos: f64, work_neg: f64| TraversalRow {
        condition: condition.into(),
        direction: direction.into(),
        name: format!("{condition}-{direction}"),
        recovery: Recovery {
            distance: 10.0,
            work_pos,
            work_neg,
            ..Recovery::default()
        },
    };
    let traversals = vec![
        t("baseline", "forward", 200.0, 100.0),
        t("ours", "forward", 150.0, 90.0),
        t("baseline-amp", "lateral", 100.0, 50.0),
        t("ours-amp", "lateral", 80.0, 40.0),
        // Ours alone in a direction: a table row, no bars.
        t("ours", "backward", 100.0, 50.0),
    ];
    let inputs = Inputs {
        episodes: &[],
        curves: &[],
        tilts: &BTreeMap::new(),
        factors: &factors,
        full: None,
        tilt_pairs: &[],
        amp_rewards: &BTreeMap::new(),
        traversals: &traversals,
    };
    let cells = hardware_cells(&inputs);
    let keys: Vec<(bool, &str)> = cells.iter().map(|c| (c.amp, c.direction)).collect();
    assert_eq!(
        keys,
        [(false, "forward"), (false, "backward"), (true, "lateral")]
    );
    let gain = |c: &HardwareCell| efficiency_gain(c.baseline.cot(), c.ours.cot()).unwrap();
    assert!((gain(&cells[0]) - 20.0).abs() < 1e-9);
    assert!((gain(&cells[2]) - 20.0).abs() < 1e-9);
    let svg = draw_hardware(&cells).unwrap();
    for label in ["No AMP", "AMP", "Forward", "Lateral"] {
        assert!(svg.contains(label), "{label}");
    }
    // Two cells with both conditions, two bars each, and two legend keys.
    assert_eq!(
        svg.matches("<rect").count() - draw_hardware(&[]).unwrap().matches("<rect").count(),
        4
    );
}

#[test]
fn empty_studies_draw_a_note_not_an_error() {
    let none = Inputs {
        episodes: &[],
        curves: &[],
        tilts: &BTreeMap::new(),
        factors: &BTreeMap::new(),
        full: None,
        tilt_pairs: &[],
        amp_rewards: &BTreeMap::new(),
        traversals: &[],
    };
    for f in FIGURES {
        let svg = render(f.name, &labels(), &none).unwrap().unwrap();
        assert!(svg.starts_with("<svg"), "{}", f.name);
    }
    assert!(render("nope", &labels(), &none).is_none());
}
