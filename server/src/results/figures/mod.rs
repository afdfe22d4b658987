//! The paper's figures rebuilt from a study's stored records, drawn as SVG
//! with plotters.
//!
//! Each figure is two steps: a `*_data` function that reduces episodes or
//! curves to what is drawn (unit-tested on constructed records), and a
//! `draw_*` function that draws it. Text is left as SVG `<text>` for the
//! browser to set, so no font files are needed.

pub(crate) mod emergence;
pub(crate) mod forward;
pub(crate) mod hardware;
pub(crate) mod joints;
#[cfg(test)]
mod tests;
pub(crate) mod tilt;

use crate::results::figures::emergence::{draw_emergence, emergence_data};
use crate::results::figures::forward::{cot_decomp_data, draw_cot_decomp};
use crate::results::figures::hardware::draw_hardware;
use crate::results::figures::joints::{draw_joint_power, draw_work_share, joint_power_data};
use crate::results::figures::tilt::draw_tilt_sweep;
use crate::results::reduce::{hardware_cells, tilt_sweep_data, work_share_data};
use crate::results::{Inputs, Reads};
use plotters::coord::Shift;
use plotters::prelude::*;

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
    pub(crate) draw: Draw,
}

/// A figure's drawing function: condition labels and inputs to SVG.
pub(crate) type Draw = fn(&[(String, String)], &Inputs) -> Result<String, DrawError>;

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
        draw: |_, i| draw_hardware(&hardware_cells(i)),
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
pub(crate) const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

pub(crate) fn colour(i: usize) -> RGBColor {
    COLOURS[i % COLOURS.len()]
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

pub(crate) fn err<E: std::fmt::Debug>(e: E) -> DrawError {
    format!("drawing failed: {e:?}")
}

/// Renders `draw` on a `w` × `h` SVG.
pub(crate) fn svg(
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
pub(crate) fn legend<'a, CT: plotters::coord::CoordTranslate>(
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
pub(crate) fn top(v: f64) -> f64 {
    if v.is_finite() && v > 0.0 {
        v * 1.15
    } else {
        1.0
    }
}

/// A line of text along the bottom of `area`, for what is missing.
pub(crate) fn note(area: &DrawingArea<SVGBackend, Shift>, text: &str) -> Result<(), DrawError> {
    let (_, h) = area.dim_in_pixel();
    area.draw(&Text::new(
        text.to_string(),
        (70, h as i32 - 18),
        ("sans-serif", 14).into_font().color(&RGBColor(150, 0, 0)),
    ))
    .map_err(err)
}

pub(crate) fn extent(values: impl Iterator<Item = f64>) -> (f64, f64) {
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
