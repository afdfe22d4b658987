//! Fig. gait_emergence (Sec. V-C).

use crate::results::figures::{DrawError, colour, err, legend, note, svg, top};
use crate::results::reduce::msd;
use analysis::describe::MeanSd;
use analysis::emergence::{self, Curve};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::BTreeMap;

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
pub(crate) const MAX_POINTS: usize = 400;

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

/// A panel's title, axis names and ranges.
pub(crate) struct Panel<'a> {
    pub(crate) caption: &'a str,
    pub(crate) x_desc: &'a str,
    pub(crate) y_desc: &'a str,
    pub(crate) x_range: (f64, f64),
    pub(crate) y_range: (f64, f64),
}

/// One line with its ± s.d. band: (label, colour, (x, mean ± s.d.) points).
pub(crate) type Band = (String, RGBColor, Vec<(f64, MeanSd)>);

/// Draws mean lines with ± s.d. bands of `series` on a panel, and a
/// marker on the abscissa at each (colour, x) of `markers`.
pub(crate) fn band_panel(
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
