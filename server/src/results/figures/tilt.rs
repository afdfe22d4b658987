//! The tilt sweep's figure (Sec. V-B).

use crate::results::figures::{DrawError, colour, err, legend, note, svg, top};
use crate::results::reduce::TiltPoint;
use analysis::describe::MeanSd;
use plotters::prelude::*;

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
