//! The paper's figures rebuilt from a study's stored records, drawn as SVG
//! with plotters.
//!
//! Each figure is two steps: a `*_data` function that reduces episodes or
//! curves to what is drawn (unit-tested on constructed records), and a
//! `draw_*` function that draws it. Text is left as SVG `<text>` for the
//! browser to set, so no font files are needed.

use std::collections::{BTreeMap, BTreeSet};

use analysis::describe::MeanSd;
use analysis::emergence::{self, Curve};
use analysis::speed;
use locomotion::metrics::EpisodeRecord;
use locomotion::stride::{self, PhaseBins};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::store::StudyEpisode;
use crate::tables::{Inputs, Reads, Selection, finite};

/// One figure: its name, what it shows, what it reads and how it is drawn
/// (the list endpoint, the OpenAPI enum of figure files and rendering all
/// read [`FIGURES`]).
pub struct FigureDef {
    /// Its name (`cot_decomp`; the file is `NAME.svg`).
    pub name: &'static str,
    /// What it shows.
    pub description: &'static str,
    /// What it reads.
    pub reads: Reads,
    /// Draws it from the condition labels and the study's inputs.
    draw: Draw,
}

/// A figure's drawing function: condition labels and inputs to SVG.
type Draw = fn(&[(String, String)], &Inputs) -> Result<String, DrawError>;

/// Figures every study offers, in the order the list endpoint gives them.
pub const FIGURES: &[FigureDef] = &[
    FigureDef {
        name: "cot_decomp",
        description: "CoT by commanded speed, each bar split into CoT⁺ (dark) and CoT⁻ (light), error bars \
         the s.d. of total CoT across seeds (Fig. cot_decomp)",
        reads: Reads::Episodes,
        draw: |l, i| draw_cot_decomp(l, &cot_decomp_data(l, i.episodes)),
    },
    FigureDef {
        name: "gait_emergence",
        description: "Emergence of sustained stepping: mean step events per episode and the fraction of \
         episodes with ≥ 5, smoothed, mean ± s.d. over seeds (Fig. gait_emergence)",
        reads: Reads::Curves,
        draw: |l, i| draw_emergence(l, &emergence_data(l, i.curves)),
    },
    FigureDef {
        name: "tilt_sweep",
        description: "Work per metre W⁺/d and (W⁺ + W⁻)/d against each condition's initial tilt, mean ± s.d. \
         over seeds (Table tilt_sweep)",
        reads: Reads::Episodes,
        draw: |l, i| draw_tilt_sweep(&tilt_sweep_data(l, i.tilts, i.episodes)),
    },
    FigureDef {
        name: "joint_power_phase",
        description: "Sagittal ankle, knee and hip power over the stride (touchdown to touchdown), \
         speed-matched over 0.5–1.4 m/s, mean ± s.d. over seeds, toe-off marked \
         (Fig. joint_power_phase)",
        reads: Reads::Episodes,
        draw: |l, i| draw_joint_power(l, &joint_power_data(l, i.episodes)),
    },
    FigureDef {
        name: "hardware_improvement",
        description: "Improvement of Ours over Baseline on hardware by commanded direction: ΔCoT (solid) \
         and ΔCoT⁺ (light), without AMP (green) and with AMP (red); positive is more \
         efficient for Ours, distances recovered from onboard sensing (Fig. real (b))",
        reads: Reads::Traversals,
        draw: |_, i| draw_hardware(&crate::tables::hardware_cells(i)),
    },
    FigureDef {
        name: "joint_work_share",
        description: "Shares of positive work among the sagittal ankle-pitch, knee and hip-pitch groups, \
         speed-matched over 0.5–1.4 m/s, with the human walking reference \
         (Fig. joint_work_share)",
        reads: Reads::Episodes,
        draw: |l, i| draw_work_share(&work_share_data(l, i.episodes)),
    },
];

/// The figure named `name`; None for an unknown name.
pub fn find(name: &str) -> Option<&'static FigureDef> {
    FIGURES.iter().find(|f| f.name == name)
}

/// Why a figure could not be drawn.
pub type DrawError = String;

/// Series colours, one per condition in definition order.
const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

fn colour(i: usize) -> RGBColor {
    COLOURS[i % COLOURS.len()]
}

/// Mean ± s.d. of `xs`; one value has s.d. 0, none gives None.
fn msd(xs: &[f64]) -> Option<MeanSd> {
    match xs.len() {
        0 => None,
        1 => Some(MeanSd {
            mean: xs[0],
            sd: 0.0,
        }),
        _ => analysis::describe::mean_sd(xs).ok(),
    }
}

fn mean(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// Per (condition, seed): the records of one selection.
fn by_seed(
    episodes: &[StudyEpisode],
    selection: Selection,
) -> BTreeMap<(String, u64), Vec<&EpisodeRecord>> {
    let mut out: BTreeMap<(String, u64), Vec<&EpisodeRecord>> = BTreeMap::new();
    for e in selection.of(episodes) {
        out.entry((e.condition.clone(), e.seed))
            .or_default()
            .push(&e.row.record);
    }
    out
}

/// Draws figure `name`; None for an unknown name.
pub fn render(
    name: &str,
    labels: &[(String, String)],
    inputs: &Inputs,
) -> Option<Result<String, DrawError>> {
    // XML 1.0 has no place for most control characters (a NUL in a label
    // made the SVG unreadable); studies submitted now cannot hold them,
    // older ones are drawn with spaces instead. Plotters escapes the rest.
    let labels: Vec<(String, String)> = labels
        .iter()
        .map(|(id, l)| (id.clone(), analysis::report::without_control_chars(l)))
        .collect();
    let labels = labels.as_slice();
    let def = find(name)?;
    Some((def.draw)(labels, inputs))
}

/// One bar of Fig. cot_decomp.
#[derive(Clone, Debug, PartialEq)]
pub struct CotBar {
    /// Condition label.
    pub label: String,
    /// Commanded speed [m/s].
    pub speed: f64,
    /// CoT⁺, CoT⁻ and total CoT across seeds (each seed: its episodes' mean).
    pub pos: MeanSd,
    /// CoT⁻.
    pub neg: MeanSd,
    /// CoT.
    pub total: MeanSd,
}

/// Fig. cot_decomp's bars, by condition (definition order) then speed.
pub fn cot_decomp_data(labels: &[(String, String)], episodes: &[StudyEpisode]) -> Vec<CotBar> {
    // (condition, speed mm/s) → per seed (CoT⁺, CoT⁻, CoT).
    type PerSeed = BTreeMap<u64, [Vec<f64>; 3]>;
    let mut per: BTreeMap<(String, i64), PerSeed> = BTreeMap::new();
    for e in Selection::FixedSpeed.of(episodes) {
        let r = &e.row.record;
        let (Some(p), Some(n), Some(c)) = (
            finite(r.metrics.cot_pos),
            finite(r.metrics.cot_neg),
            finite(r.metrics.cot),
        ) else {
            continue;
        };
        let key = (e.condition.clone(), (e.row.speed * 1000.0).round() as i64);
        let s = per.entry(key).or_default().entry(e.seed).or_default();
        s[0].push(p);
        s[1].push(n);
        s[2].push(c);
    }
    let mut out = Vec::new();
    for (id, label) in labels {
        for ((cond, speed), seeds) in per.range((id.clone(), i64::MIN)..=(id.clone(), i64::MAX)) {
            debug_assert_eq!(cond, id);
            let seed_means =
                |k: usize| -> Vec<f64> { seeds.values().filter_map(|s| mean(&s[k])).collect() };
            let (Some(pos), Some(neg), Some(total)) = (
                msd(&seed_means(0)),
                msd(&seed_means(1)),
                msd(&seed_means(2)),
            ) else {
                continue;
            };
            out.push(CotBar {
                label: label.clone(),
                speed: *speed as f64 / 1000.0,
                pos,
                neg,
                total,
            });
        }
    }
    out
}

/// One condition's smoothed emergence curves, mean ± s.d. over seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct EmergenceSeries {
    /// Condition label.
    pub label: String,
    /// Update index per point.
    pub updates: Vec<u64>,
    /// Mean step events per episode.
    pub steps: Vec<MeanSd>,
    /// Fraction of episodes with ≥ 5 step events.
    pub fraction: Vec<MeanSd>,
}

/// Points kept per emergence curve (the SVG stays small at 15,000 updates).
const MAX_POINTS: usize = 400;

/// Fig. gait_emergence: each seed's curves smoothed with the scaled
/// 500-update moving average (Sec. V-C), then mean ± s.d. over seeds at
/// each update every seed has.
pub fn emergence_data(
    labels: &[(String, String)],
    curves: &[(String, u64, u64, Curve)],
) -> Vec<EmergenceSeries> {
    let mut out = Vec::new();
    for (id, label) in labels {
        // update → per seed (steps, fraction).
        let mut at: BTreeMap<u64, Vec<(f64, f64)>> = BTreeMap::new();
        let mut seeds = 0;
        for (_, _, updates, c) in curves.iter().filter(|c| &c.0 == id) {
            let w = emergence::scaled_window(*updates);
            let (Ok(s), Ok(f)) = (
                emergence::moving_average(&c.step_events, w),
                emergence::moving_average(&c.fraction_five_steps, w),
            ) else {
                continue;
            };
            seeds += 1;
            for ((u, s), f) in c.updates.iter().zip(s).zip(f) {
                if let (Some(s), Some(f)) = (s, f) {
                    at.entry(*u).or_default().push((s, f));
                }
            }
        }
        let full: Vec<(u64, Vec<(f64, f64)>)> =
            at.into_iter().filter(|(_, v)| v.len() == seeds).collect();
        let stride = full.len().div_ceil(MAX_POINTS).max(1);
        let mut series = EmergenceSeries {
            label: label.clone(),
            updates: Vec::new(),
            steps: Vec::new(),
            fraction: Vec::new(),
        };
        for (u, v) in full.iter().step_by(stride) {
            let s: Vec<f64> = v.iter().map(|x| x.0).collect();
            let f: Vec<f64> = v.iter().map(|x| x.1).collect();
            if let (Some(s), Some(f)) = (msd(&s), msd(&f)) {
                series.updates.push(*u);
                series.steps.push(s);
                series.fraction.push(f);
            }
        }
        out.push(series);
    }
    out
}

/// One condition's point of the tilt sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct TiltPoint {
    /// Condition label.
    pub label: String,
    /// θ_init [deg] (0 without the tilted-gravity field).
    pub theta_deg: f64,
    /// W⁺/d [J/m] across seeds.
    pub work_pos_per_m: MeanSd,
    /// (W⁺ + W⁻)/d [J/m].
    pub work_per_m: MeanSd,
    /// Survival over the fixed-speed episodes, across seeds.
    pub survival: MeanSd,
    /// Seeds whose survival is below [`FAILED_SURVIVAL`].
    pub failed: usize,
    /// Seeds.
    pub seeds: usize,
}

/// A seed counts as failed to converge when fewer than half its fixed-speed
/// episodes survive (our reading of Table tilt_sweep's "Failed seeds"; the
/// paper gives no threshold).
pub const FAILED_SURVIVAL: f64 = 0.5;

/// The tilt sweep: per condition, each seed's mean work per metre over its
/// fixed-speed episodes of at least 0.5 m, then mean ± s.d. across seeds.
pub fn tilt_sweep_data(
    labels: &[(String, String)],
    tilts: &BTreeMap<String, f64>,
    episodes: &[StudyEpisode],
) -> Vec<TiltPoint> {
    let groups = by_seed(episodes, Selection::FixedSpeed);
    let mut out = Vec::new();
    for (id, label) in labels {
        let (mut wp, mut w, mut surv) = (Vec::new(), Vec::new(), Vec::new());
        for ((c, _), recs) in &groups {
            if c != id {
                continue;
            }
            let a: Vec<f64> = recs
                .iter()
                .filter_map(|r| finite(r.metrics.work_pos_per_m))
                .collect();
            let b: Vec<f64> = recs
                .iter()
                .filter_map(|r| finite(r.metrics.work_per_m))
                .collect();
            let alive: Vec<f64> = recs.iter().map(|r| r.survived()).collect();
            if let (Some(a), Some(b), Some(v)) = (mean(&a), mean(&b), mean(&alive)) {
                wp.push(a);
                w.push(b);
                surv.push(v);
            }
        }
        if let (Some(theta), Some(a), Some(b), Some(v)) =
            (tilts.get(id), msd(&wp), msd(&w), msd(&surv))
        {
            out.push(TiltPoint {
                label: label.clone(),
                theta_deg: *theta,
                work_pos_per_m: a,
                work_per_m: b,
                survival: v,
                failed: surv.iter().filter(|v| **v < FAILED_SURVIVAL).count(),
                seeds: wp.len(),
            });
        }
    }
    out
}

/// One condition's phase-resolved power, mean ± s.d. over seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct PowerSeries {
    /// Condition label.
    pub label: String,
    /// Per sagittal group (ankle pitch, knee, hip pitch), per phase point [W/kg].
    pub power: [Vec<MeanSd>; 3],
    /// Mean toe-off [% of stride].
    pub toe_off: f64,
    /// Seeds with strides.
    pub seeds: usize,
}

/// The phase analysis' input: per (condition, seed) the pooled stride bins
/// of the forward-phase episodes.
pub fn pooled_phase_bins(episodes: &[StudyEpisode]) -> BTreeMap<(String, u64), PhaseBins> {
    let mut out: BTreeMap<(String, u64), PhaseBins> = BTreeMap::new();
    for ((c, seed), recs) in by_seed(episodes, Selection::ForwardPhase) {
        let pool = out.entry((c, seed)).or_default();
        for r in recs {
            pool.merge(&r.summary.phase);
        }
    }
    out
}

/// The speed bins every (condition, seed) with strides has populated:
/// the speed-matched range of App. C.
pub fn common_bins(pools: &BTreeMap<(String, u64), PhaseBins>) -> Vec<usize> {
    let mut common: Option<BTreeSet<usize>> = None;
    for b in pools.values().filter(|b| !b.is_empty()) {
        let p: BTreeSet<usize> = b.populated().into_iter().collect();
        common = Some(match common {
            None => p,
            Some(c) => c.intersection(&p).copied().collect(),
        });
    }
    common.map(|c| c.into_iter().collect()).unwrap_or_default()
}

/// Table appjoint2's metrics per condition, one per seed with strides, over
/// the speed bins common to every run with strides (returned first).
pub fn phase_metrics_by_seed(
    labels: &[(String, String)],
    episodes: &[StudyEpisode],
) -> (Vec<usize>, Vec<(String, Vec<stride::PhaseMetrics>)>) {
    let pools = pooled_phase_bins(episodes);
    let bins = common_bins(&pools);
    let metrics = labels
        .iter()
        .map(|(id, label)| {
            let m = pools
                .iter()
                .filter(|((c, _), _)| c == id)
                .filter_map(|(_, b)| b.profile(&bins))
                .map(|p| p.metrics())
                .collect();
            (label.clone(), m)
        })
        .collect();
    (bins, metrics)
}

/// Fig. joint_power_phase over the bins common to every run with strides.
pub fn joint_power_data(
    labels: &[(String, String)],
    episodes: &[StudyEpisode],
) -> Vec<PowerSeries> {
    let pools = pooled_phase_bins(episodes);
    let bins = common_bins(&pools);
    let mut out = Vec::new();
    for (id, label) in labels {
        let profiles: Vec<_> = pools
            .iter()
            .filter(|((c, _), _)| c == id)
            .filter_map(|(_, b)| b.profile(&bins))
            .collect();
        let power = std::array::from_fn(|g| {
            (0..stride::PHASE_POINTS)
                .filter_map(|p| msd(&profiles.iter().map(|x| x.power[g][p]).collect::<Vec<_>>()))
                .collect()
        });
        out.push(PowerSeries {
            label: label.clone(),
            power,
            toe_off: mean(
                &profiles
                    .iter()
                    .map(|p| 100.0 * p.toe_off)
                    .collect::<Vec<_>>(),
            )
            .unwrap_or(f64::NAN),
            seeds: profiles.len(),
        });
    }
    out
}

/// One row of Fig. joint_work_share.
#[derive(Clone, Debug, PartialEq)]
pub struct ShareRow {
    /// Condition label (or the human reference).
    pub label: String,
    /// Ankle-pitch, knee and hip-pitch shares [%].
    pub shares: [MeanSd; 3],
}

/// Human walking reference (Farris & Sawicki 2012, cited in Sec. V-F):
/// ankle 40–50 %, knee 14–17 %, hip 40–50 %, as normalised midpoints.
pub fn human_reference() -> ShareRow {
    let mid = [45.0, 15.5, 45.0];
    let total: f64 = mid.iter().sum();
    ShareRow {
        label: "Human walking (reference)".into(),
        shares: mid.map(|m| MeanSd {
            mean: 100.0 * m / total,
            sd: 0.0,
        }),
    }
}

/// Fig. joint_work_share: per-episode shares of the forward commands
/// ([`Selection::forward_commands`]: "the work-share analysis draws its
/// forward commands from the full omnidirectional distribution", Sec.
/// IV-D), speed-matched in 0.1 m/s bins over 0.5–1.4 m/s, per seed, then
/// mean ± s.d. across seeds. Conditions without a common speed range are
/// left out.
pub fn work_share_data(labels: &[(String, String)], episodes: &[StudyEpisode]) -> Vec<ShareRow> {
    let selection = Selection::forward_commands(episodes);
    let per_group: Vec<Option<speed::SpeedMatched>> = (0..3)
        .map(|g| {
            let eps: Vec<speed::Episode> = selection
                .of(episodes)
                .filter_map(|e| {
                    let shares = e.row.record.metrics.group_work_shares?;
                    Some(speed::Episode {
                        condition: e.condition.clone(),
                        seed: e.seed,
                        speed: finite(Some(e.row.record.summary.mean_speed))?,
                        value: finite(Some(shares[g]))?,
                    })
                })
                .collect();
            speed::compare(&eps, stride::BIN_WIDTH, Some(stride::SPEED_RANGE)).ok()
        })
        .collect();
    let mut out = Vec::new();
    for (id, label) in labels {
        let shares: Option<Vec<MeanSd>> = per_group
            .iter()
            .map(|m| m.as_ref().and_then(|m| m.per_seed.get(id)))
            .map(|s| s.and_then(|s| msd(&s.values().copied().collect::<Vec<_>>())))
            .collect();
        if let Some(s) = shares {
            out.push(ShareRow {
                label: label.clone(),
                shares: [s[0], s[1], s[2]],
            });
        }
    }
    out.push(human_reference());
    out
}

// ---- drawing ------------------------------------------------------------

fn err<E: std::fmt::Debug>(e: E) -> DrawError {
    format!("drawing failed: {e:?}")
}

/// Renders `draw` on a `w` × `h` SVG.
fn svg(
    w: u32,
    h: u32,
    draw: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> Result<(), DrawError>,
) -> Result<String, DrawError> {
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        draw(&root)?;
        root.present().map_err(err)?;
    }
    Ok(buf)
}

/// The series legend every figure draws, at `position`: a light box with a
/// black border.
fn legend<'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, CT>,
    position: SeriesLabelPosition,
) -> Result<(), DrawError> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)
}

/// Upper end of an axis holding `v` (with headroom; 1 when nothing is drawn).
fn top(v: f64) -> f64 {
    if v.is_finite() && v > 0.0 {
        v * 1.15
    } else {
        1.0
    }
}

/// A line of text along the bottom of `area`, for what is missing.
fn note(area: &DrawingArea<SVGBackend, Shift>, text: &str) -> Result<(), DrawError> {
    let (_, h) = area.dim_in_pixel();
    area.draw(&Text::new(
        text.to_string(),
        (70, h as i32 - 18),
        ("sans-serif", 14).into_font().color(&RGBColor(150, 0, 0)),
    ))
    .map_err(err)
}

/// Fig. cot_decomp: grouped bars, one group per speed, one bar per
/// condition, CoT⁺ dark below CoT⁻ light, s.d. of total CoT as error bar.
pub fn draw_cot_decomp(labels: &[(String, String)], bars: &[CotBar]) -> Result<String, DrawError> {
    svg(900, 480, |root| {
        let speeds: Vec<f64> = {
            let mut s: Vec<f64> = bars.iter().map(|b| b.speed).collect();
            s.sort_by(f64::total_cmp);
            s.dedup();
            s
        };
        let ymax = top(bars
            .iter()
            .map(|b| b.total.mean + b.total.sd)
            .fold(0.0, f64::max));
        let n = labels.len().max(1) as f64;
        let mut chart = ChartBuilder::on(root)
            .caption("Cost of transport by commanded speed", ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(-0.5f64..(speeds.len().max(1) as f64 - 0.5), 0f64..ymax)
            .map_err(err)?;
        let labels_at = speeds.clone();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(speeds.len().max(1))
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    labels_at
                        .get(i as usize)
                        .map(|v| format!("{v:.1} m/s"))
                        .unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .y_desc("CoT")
            .x_desc("commanded speed")
            .draw()
            .map_err(err)?;
        if bars.is_empty() {
            return note(root, "No fixed-speed episodes with CoT yet.");
        }
        let width = 0.8 / n;
        for (ci, (_, label)) in labels.iter().enumerate() {
            let c = colour(ci);
            let mine: Vec<&CotBar> = bars.iter().filter(|b| &b.label == label).collect();
            let x0 = |b: &CotBar| {
                let si = speeds.iter().position(|s| *s == b.speed).unwrap_or(0) as f64;
                si - 0.4 + ci as f64 * width
            };
            chart
                .draw_series(mine.iter().map(|b| {
                    let x = x0(b);
                    Rectangle::new([(x, 0.0), (x + width * 0.9, b.pos.mean)], c.filled())
                }))
                .map_err(err)?
                .label(label.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
            chart
                .draw_series(mine.iter().map(|b| {
                    let x = x0(b);
                    Rectangle::new(
                        [(x, b.pos.mean), (x + width * 0.9, b.pos.mean + b.neg.mean)],
                        c.mix(0.4).filled(),
                    )
                }))
                .map_err(err)?;
            chart
                .draw_series(mine.iter().map(|b| {
                    let xm = x0(b) + width * 0.45;
                    PathElement::new(
                        vec![
                            (xm, b.total.mean - b.total.sd),
                            (xm, b.total.mean + b.total.sd),
                        ],
                        BLACK.stroke_width(1),
                    )
                }))
                .map_err(err)?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft)
    })
}

/// A panel's title, axis names and ranges.
struct Panel<'a> {
    caption: &'a str,
    x_desc: &'a str,
    y_desc: &'a str,
    x_range: (f64, f64),
    y_range: (f64, f64),
}

/// One line with its ± s.d. band: (label, colour, (x, mean ± s.d.) points).
type Band = (String, RGBColor, Vec<(f64, MeanSd)>);

/// Draws mean lines with ± s.d. bands of `series` on a panel, and a
/// marker on the abscissa at each (colour, x) of `markers`.
fn band_panel(
    area: &DrawingArea<SVGBackend, Shift>,
    panel: &Panel,
    series: &[Band],
    markers: &[(RGBColor, f64)],
) -> Result<(), DrawError> {
    let Panel {
        caption,
        x_desc,
        y_desc,
        x_range,
        y_range,
    } = *panel;
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(52)
        .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .draw()
        .map_err(err)?;
    for (label, c, pts) in series {
        let c = *c;
        if pts.is_empty() {
            // Still named in the legend, so that a missing series is visible.
            chart
                .draw_series(std::iter::once(PathElement::new(
                    Vec::<(f64, f64)>::new(),
                    c,
                )))
                .map_err(err)?
                .label(format!("{label} (no data)"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 14, y)], c.stroke_width(1))
                });
            continue;
        }
        let mut poly: Vec<(f64, f64)> = pts.iter().map(|(x, m)| (*x, m.mean + m.sd)).collect();
        poly.extend(pts.iter().rev().map(|(x, m)| (*x, m.mean - m.sd)));
        chart
            .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.2).filled())))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                pts.iter().map(|(x, m)| (*x, m.mean)).collect::<Vec<_>>(),
                c.stroke_width(2),
            )))
            .map_err(err)?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], c.stroke_width(2)));
    }
    for (c, x) in markers.iter().filter(|m| m.1.is_finite()) {
        chart
            .draw_series(std::iter::once(TriangleMarker::new(
                (*x, y_range.0),
                6,
                c.filled(),
            )))
            .map_err(err)?;
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)
}

fn extent(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo.is_finite() && hi > lo {
        let pad = 0.08 * (hi - lo);
        (lo - pad, hi + pad)
    } else if lo.is_finite() {
        (lo - 1.0, lo + 1.0)
    } else {
        (0.0, 1.0)
    }
}

/// Fig. gait_emergence: step events (left) and the ≥ 5-step fraction (right).
pub fn draw_emergence(
    labels: &[(String, String)],
    series: &[EmergenceSeries],
) -> Result<String, DrawError> {
    svg(1000, 420, |root| {
        if series.iter().all(|s| s.updates.is_empty()) {
            return note(root, "No training curves of succeeded runs yet.");
        }
        let panels = root.split_evenly((1, 2));
        let umax = series
            .iter()
            .flat_map(|s| s.updates.last().copied())
            .max()
            .unwrap_or(1)
            .max(1) as f64;
        let colour_of = |l: &str| colour(labels.iter().position(|x| x.1 == l).unwrap_or(0));
        // One band per condition of the quantity `get` picks.
        let bands = |get: fn(&EmergenceSeries) -> &[MeanSd]| -> Vec<Band> {
            series
                .iter()
                .map(|s| {
                    let pts = s
                        .updates
                        .iter()
                        .zip(get(s))
                        .map(|(u, m)| (*u as f64, *m))
                        .collect();
                    (s.label.clone(), colour_of(&s.label), pts)
                })
                .collect()
        };
        let steps = bands(|s| &s.steps);
        let smax = top(series
            .iter()
            .flat_map(|s| s.steps.iter().map(|m| m.mean + m.sd))
            .fold(0.0, f64::max));
        band_panel(
            &panels[0],
            &Panel {
                caption: "Step events per episode",
                x_desc: "PPO update",
                y_desc: "step events",
                x_range: (0.0, umax),
                y_range: (0.0, smax),
            },
            &steps,
            &[],
        )?;
        let frac = bands(|s| &s.fraction);
        band_panel(
            &panels[1],
            &Panel {
                caption: "Episodes with ≥ 5 step events",
                x_desc: "PPO update",
                y_desc: "fraction",
                x_range: (0.0, umax),
                y_range: (0.0, 1.05),
            },
            &frac,
            &[],
        )
    })
}

/// The tilt sweep: W⁺/d and (W⁺ + W⁻)/d against θ_init with s.d. bars.
pub fn draw_tilt_sweep(points: &[TiltPoint]) -> Result<String, DrawError> {
    svg(760, 460, |root| {
        let mut pts: Vec<&TiltPoint> = points.iter().collect();
        pts.sort_by(|a, b| a.theta_deg.total_cmp(&b.theta_deg));
        let xmax = pts.iter().map(|p| p.theta_deg).fold(0.0, f64::max).max(1.0) + 0.5;
        let ymax = top(pts
            .iter()
            .map(|p| p.work_per_m.mean + p.work_per_m.sd)
            .fold(0.0, f64::max));
        let mut chart = ChartBuilder::on(root)
            .caption("Initial-tilt sweep: work per metre", ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(-0.5f64..xmax, 0f64..ymax)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("θ_init [deg]")
            .y_desc("work per metre [J/m]")
            .draw()
            .map_err(err)?;
        if pts.is_empty() {
            return note(root, "No fixed-speed episodes of at least 0.5 m yet.");
        }
        type Get = fn(&TiltPoint) -> MeanSd;
        let series: [(&str, RGBColor, Get); 2] = [
            ("W⁺/d", colour(0), |p| p.work_pos_per_m),
            ("(W⁺ + W⁻)/d", colour(3), |p| p.work_per_m),
        ];
        for (name, c, get) in series {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    pts.iter()
                        .map(|p| (p.theta_deg, get(p).mean))
                        .collect::<Vec<_>>(),
                    c.stroke_width(2),
                )))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 14, y)], c.stroke_width(2))
                });
            chart
                .draw_series(
                    pts.iter()
                        .map(|p| Circle::new((p.theta_deg, get(p).mean), 4, c.filled())),
                )
                .map_err(err)?;
            chart
                .draw_series(pts.iter().map(|p| {
                    let m = get(p);
                    PathElement::new(
                        vec![(p.theta_deg, m.mean - m.sd), (p.theta_deg, m.mean + m.sd)],
                        c.stroke_width(1),
                    )
                }))
                .map_err(err)?;
        }
        // Each point's condition, under it.
        for p in &pts {
            chart
                .draw_series(std::iter::once(Text::new(
                    p.label.clone(),
                    (p.theta_deg, p.work_pos_per_m.mean - p.work_pos_per_m.sd),
                    ("sans-serif", 11).into_font(),
                )))
                .map_err(err)?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)
    })
}

/// Fig. joint_power_phase: one panel per sagittal group, each with its own
/// vertical scale, toe-off marked on the abscissa.
pub fn draw_joint_power(
    labels: &[(String, String)],
    series: &[PowerSeries],
) -> Result<String, DrawError> {
    svg(1200, 400, |root| {
        let panels = root.split_evenly((1, 3));
        let names = ["Ankle pitch", "Knee", "Hip pitch"];
        for (g, panel) in panels.iter().enumerate() {
            let data: Vec<_> = series
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let pts = s.power[g]
                        .iter()
                        .enumerate()
                        .map(|(p, m)| (p as f64, *m))
                        .collect();
                    let label = s.label.clone();
                    let ci = labels.iter().position(|l| l.1 == s.label).unwrap_or(i);
                    (label, colour(ci), pts)
                })
                .collect();
            let (lo, hi) = extent(series.iter().flat_map(|s| {
                s.power[g]
                    .iter()
                    .flat_map(|m| [m.mean - m.sd, m.mean + m.sd])
            }));
            let markers: Vec<(RGBColor, f64)> = series
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    (
                        colour(labels.iter().position(|l| l.1 == s.label).unwrap_or(i)),
                        s.toe_off,
                    )
                })
                .collect();
            band_panel(
                panel,
                &Panel {
                    caption: names[g],
                    x_desc: "stride [%]",
                    y_desc: "power [W/kg]",
                    x_range: (0.0, 100.0),
                    y_range: (lo, hi),
                },
                &data,
                &markers,
            )?;
        }
        if series.iter().all(|s| s.seeds == 0) {
            note(
                root,
                "No accepted strides (0.20–1.5 s, stance 30–95 %, 0.5–1.4 m/s) in the forward-phase episodes.",
            )?;
        }
        Ok(())
    })
}

/// Fig. joint_work_share: one stacked bar per condition summing to 100 %.
pub fn draw_work_share(rows: &[ShareRow]) -> Result<String, DrawError> {
    svg(900, 80 + 48 * rows.len().max(1) as u32, |root| {
        let n = rows.len().max(1) as f64;
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Positive work among the sagittal joint groups",
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(220)
            .build_cartesian_2d(0f64..128f64, 0f64..n)
            .map_err(err)?;
        let names: Vec<String> = rows.iter().map(|r| r.label.clone()).collect();
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(rows.len().max(1) * 2 + 1)
            .y_label_formatter(&|y| {
                // Labels at each bar's centre (k + 0.5).
                let k = y - 0.5;
                if (k - k.round()).abs() < 1e-6 && k >= 0.0 {
                    names.get(k.round() as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            // The axis runs past 100 % only to leave room for the legend.
            .x_label_formatter(&|x| {
                if *x <= 100.0 {
                    format!("{x:.0}")
                } else {
                    String::new()
                }
            })
            .x_desc("share of positive work [%]")
            .draw()
            .map_err(err)?;
        let groups = ["Ankle pitch", "Knee", "Hip pitch"];
        for (g, name) in groups.iter().enumerate() {
            let c = colour(g);
            chart
                .draw_series(rows.iter().enumerate().map(|(k, r)| {
                    let x0: f64 = r.shares[..g].iter().map(|m| m.mean).sum();
                    let y = k as f64;
                    let style = if r.label == human_reference().label {
                        c.mix(0.35).filled()
                    } else {
                        c.filled()
                    };
                    Rectangle::new([(x0, y + 0.15), (x0 + r.shares[g].mean, y + 0.85)], style)
                }))
                .map_err(err)?
                .label(*name)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)
    })
}

/// Fig. real (b): per direction, ΔCoT and ΔCoT⁺ of Ours against Baseline
/// without and with AMP (green and red, as the paper colours them; ΔCoT⁺,
/// hatched in the paper, is the lighter bar here).
pub fn draw_hardware(cells: &[crate::tables::HardwareCell]) -> Result<String, DrawError> {
    use crate::tables::efficiency_gain;
    // (direction index, AMP, ΔCoT, ΔCoT⁺) of the cells with both conditions.
    let bars: Vec<(usize, bool, f64, f64)> = cells
        .iter()
        .filter_map(|c| {
            let d = protocol::TRAVERSAL_DIRECTIONS
                .iter()
                .position(|x| *x == c.direction)?;
            let total = efficiency_gain(c.baseline.cot(), c.ours.cot())?;
            let pos = efficiency_gain(c.baseline.cot_pos(), c.ours.cot_pos())?;
            Some((d, c.amp, total, pos))
        })
        .collect();
    let span = bars
        .iter()
        .flat_map(|b| [b.2.abs(), b.3.abs()])
        .fold(5.0f64, f64::max)
        * 1.2;
    svg(800, 420, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Hardware: improvement of Ours over Baseline",
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(0f64..3f64, -span..span)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(7)
            .x_label_formatter(&|x| {
                let k = x - 0.5;
                if (k - k.round()).abs() < 1e-6 && (0.0..3.0).contains(&k) {
                    ["Forward", "Backward", "Lateral"][k.round() as usize].to_string()
                } else {
                    String::new()
                }
            })
            .y_desc("improvement [%]")
            .draw()
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, 0.0), (3.0, 0.0)],
                BLACK,
            )))
            .map_err(err)?;
        for (amp, name, c) in [
            (false, "No AMP", RGBColor(46, 125, 50)),
            (true, "AMP", RGBColor(198, 40, 40)),
        ] {
            let offset = if amp { 0.5 } else { 0.1 };
            chart
                .draw_series(bars.iter().filter(|b| b.1 == amp).flat_map(|b| {
                    let x = b.0 as f64 + offset;
                    [
                        Rectangle::new([(x, 0.0), (x + 0.18, b.2)], c.filled()),
                        Rectangle::new([(x + 0.2, 0.0), (x + 0.38, b.3)], c.mix(0.4).filled()),
                    ]
                }))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tables::{FIXED_SPEED, FORWARD_PHASE};
    use protocol::EpisodeRow;
    use serde_json::{Value, json};

    fn ep(condition: &str, seed: u64, protocol: &str, speed: f64, record: Value) -> StudyEpisode {
        StudyEpisode {
            condition: condition.into(),
            seed,
            row: EpisodeRow {
                protocol: protocol.into(),
                speed,
                episode: 0,
                record: crate::tables::typed(record),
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
        let cells = crate::tables::hardware_cells(&inputs);
        let keys: Vec<(bool, &str)> = cells.iter().map(|c| (c.amp, c.direction)).collect();
        assert_eq!(
            keys,
            [(false, "forward"), (false, "backward"), (true, "lateral")]
        );
        let gain = |c: &crate::tables::HardwareCell| {
            crate::tables::efficiency_gain(c.baseline.cot(), c.ours.cot()).unwrap()
        };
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
}
