//! Fig. joint_power_phase and Fig. joint_work_share (Sec. V-F).

use crate::results::figures::emergence::{Panel, band_panel};
use crate::results::figures::{DrawError, colour, err, extent, legend, note, svg};
use crate::results::reduce::{
    ShareRow, common_bins, human_reference, mean, msd, pooled_phase_bins,
};
use crate::store::StudyEpisode;
use analysis::describe::MeanSd;
use locomotion::stride;
use plotters::prelude::*;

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
