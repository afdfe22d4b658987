//! The curriculum schedule of Sec. III-B and III-D: β(k), σ(k), θ(k), the
//! direction-dependent tilt coefficient a(u), θ_eff, the command sectors and
//! the yaw range. Pure functions of the counter k (episode-equivalent units)
//! and the command, so each is tested against hand-computed values.

use std::f64::consts::FRAC_PI_4;

/// ε_v of Sec. III-A: keeps the command direction finite at zero speed.
pub const EPS_V: f64 = 1e-6;

/// The schedule's breakpoints, in curriculum episodes (tab:impl_pdw).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Schedule {
    /// End of full assistance K_w (100 forward, 150 omnidirectional).
    pub k_w: f64,
    /// End of the linear transition K_t (200).
    pub k_t: f64,
    /// End of training K_final (360).
    pub k_final: f64,
}

impl Schedule {
    /// β(k) = clip((k − K_w)/(K_t − K_w), 0, 1)  (Sec. III-B, eq. for β).
    pub fn beta(&self, k: f64) -> f64 {
        if self.k_t <= self.k_w {
            // A zero-length transition is a step at K_w.
            return if k >= self.k_w { 1.0 } else { 0.0 };
        }
        ((k - self.k_w) / (self.k_t - self.k_w)).clamp(0.0, 1.0)
    }

    /// σ(k) = 1 − β(k): the remaining assistance.
    pub fn sigma(&self, k: f64) -> f64 {
        1.0 - self.beta(k)
    }

    /// The curriculum counter after `update` of `updates` PPO updates.
    ///
    /// tab:impl_pdw maps episodes to updates linearly with K_final at the
    /// last update (360 episodes ≈ 15,000 updates, i.e. k = 24 u / 1000 at the
    /// paper's 24 steps per update and 1000-step episodes); a smaller scale
    /// keeps that proportion, so the schedule covers the same fractions of
    /// training at every scale.
    pub fn k_at(&self, update: u64, updates: u64) -> f64 {
        if updates == 0 {
            return self.k_final;
        }
        self.k_final * update as f64 / updates as f64
    }
}

/// θ(k) = θ_init σ(k) [rad]; a permanent tilt keeps θ_init throughout.
pub fn theta(theta_init: f64, sigma: f64, permanent: bool) -> f64 {
    if permanent {
        theta_init
    } else {
        theta_init * sigma
    }
}

/// u_t = v_x* / max(s*, ε_v): the command's sagittal alignment (Sec. III-B).
pub fn sagittal_alignment(cmd_vx: f64, cmd_vy: f64) -> f64 {
    let s = cmd_vx.hypot(cmd_vy);
    cmd_vx / s.max(EPS_V)
}

/// a(u) = [u]₊ − ρ [−u]₊ with ρ = sin θ_back / sin θ_init (Sec. III-B).
pub fn tilt_coefficient(u: f64, theta_init: f64, theta_back: f64) -> f64 {
    let s_init = theta_init.sin();
    // With no forward tilt there is nothing to scale: the field is zero
    // whatever a(u) is, so ρ is taken as 0 rather than 0/0.
    let rho = if s_init.abs() > 0.0 {
        theta_back.sin() / s_init
    } else {
        0.0
    };
    u.max(0.0) - rho * (-u).max(0.0)
}

/// θ_eff = arcsin(sin θ(k) · a(u)) (Sec. III-B).
pub fn theta_eff(theta_k: f64, a: f64) -> f64 {
    (theta_k.sin() * a).clamp(-1.0, 1.0).asin()
}

/// Half-width of each sagittal command sector, ψ_max(k) = π/4 + (π/4) β(k) (Sec. III-D).
pub fn sector_half_width(beta: f64) -> f64 {
    FRAC_PI_4 + FRAC_PI_4 * beta
}

/// The yaw-rate range, ω_max(k) = β(k) ω_max^final (Sec. III-D).
pub fn yaw_range(beta: f64, omega_final: f64) -> f64 {
    beta * omega_final
}
