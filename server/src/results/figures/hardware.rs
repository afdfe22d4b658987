//! Fig. real (b): the hardware improvement (Sec. V-G).

use crate::results::figures::{DrawError, err, legend, svg};
use crate::results::reduce::{HardwareCell, efficiency_gain};
use plotters::prelude::*;

/// Fig. real (b): per direction, ΔCoT and ΔCoT⁺ of Ours against Baseline
/// without and with AMP (green and red, as the paper colours them; ΔCoT⁺,
/// hatched in the paper, is the lighter bar here).
pub fn draw_hardware(cells: &[HardwareCell]) -> Result<String, DrawError> {
    use efficiency_gain;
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
