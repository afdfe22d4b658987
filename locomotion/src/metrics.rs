//! Evaluation quantities accumulated along an episode (Sec. IV-D).

/// The distance travelled d of Sec. IV-D ("the distance travelled in an
/// episode"): the path length of the base in the horizontal plane, summed
/// over control steps. Under a yaw-rate command a robot walks an arc, whose
/// chord (the displacement, kept beside it) can be a small fraction of the
/// path; CoT, the 0.5 m exclusion and the realised speed d / (T Δt) use the
/// path, as the paper does.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PathLength {
    start: [f64; 2],
    last: [f64; 2],
    path: f64,
}

impl PathLength {
    /// A path starting at `xy`.
    pub fn start(xy: [f64; 2]) -> Self {
        PathLength {
            start: xy,
            last: xy,
            path: 0.0,
        }
    }

    /// The base reached `xy` at the end of a control step.
    pub fn push(&mut self, xy: [f64; 2]) {
        self.path += (xy[0] - self.last[0]).hypot(xy[1] - self.last[1]);
        self.last = xy;
    }

    /// Path length so far [m].
    pub fn travelled(&self) -> f64 {
        self.path
    }

    /// Straight-line displacement from the start [m].
    pub fn displacement(&self) -> f64 {
        (self.last[0] - self.start[0]).hypot(self.last[1] - self.start[1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Driven once around a circle of radius 2 m at 1 m/s, sampled at 50 Hz:
    /// the path is the circumference (the polygon's error is ~1e-5 here), the
    /// displacement is the chord back to the start, 0.
    #[test]
    fn a_circle_travels_its_circumference_and_returns_home() {
        let (r, v, dt) = (2.0f64, 1.0f64, 0.02f64);
        let period = 2.0 * std::f64::consts::PI * r / v;
        let steps = (period / dt).round() as usize;
        let at = |k: usize| {
            let phi = v * dt * k as f64 / r;
            [3.0 + r * phi.cos(), -1.0 + r * phi.sin()]
        };
        let mut p = PathLength::start(at(0));
        for k in 1..=steps / 4 {
            p.push(at(k));
        }
        // A quarter circle: path πr/2, chord r√2.
        let quarter = std::f64::consts::PI * r / 2.0;
        assert!((p.travelled() - quarter).abs() < 0.01 * quarter);
        assert!((p.displacement() - r * 2f64.sqrt()).abs() < 1e-2);
        for k in steps / 4 + 1..=steps {
            p.push(at(k));
        }
        let circumference = 2.0 * std::f64::consts::PI * r;
        assert!((p.travelled() - circumference).abs() < 0.01 * circumference);
        assert!(p.displacement() < 0.05, "{}", p.displacement());
    }
}
