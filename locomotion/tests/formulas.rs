//! Every formula of the task against hand-computed values (Sec. III, tables
//! tab:impl_basereward and tab:impl_pdw).

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use locomotion::command::{dead_zone, in_sectors};
use locomotion::curriculum::*;
use locomotion::reward::*;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

const FORWARD: Schedule = Schedule {
    k_w: 100.0,
    k_t: 200.0,
    k_final: 360.0,
};

#[test]
fn beta_sigma_theta_at_and_between_the_breakpoints() {
    // β = clip((k − K_w)/(K_t − K_w), 0, 1), σ = 1 − β, θ = θ_init σ.
    for (k, beta) in [
        (0.0, 0.0),
        (100.0, 0.0),
        (125.0, 0.25),
        (150.0, 0.5),
        (199.0, 0.99),
        (200.0, 1.0),
        (360.0, 1.0),
    ] {
        assert!(close(FORWARD.beta(k), beta, 1e-12), "β({k})");
        assert!(close(FORWARD.sigma(k), 1.0 - beta, 1e-12), "σ({k})");
        let th = theta(5f64.to_radians(), FORWARD.sigma(k), false);
        assert!(close(th.to_degrees(), 5.0 * (1.0 - beta), 1e-9), "θ({k})");
    }
    // The omnidirectional schedule: K_w = 150.
    let omni = Schedule {
        k_w: 150.0,
        ..FORWARD
    };
    assert!(close(omni.beta(175.0), 0.5, 1e-12));
    assert!(close(omni.beta(150.0), 0.0, 1e-12));
}

#[test]
fn curriculum_counter_maps_to_updates_as_the_paper_note() {
    // tab:impl_pdw note: 150, 100, 200, 360 episodes ≈ 6250, 4167, 8333, 15,000 updates.
    for (update, k) in [(6250, 150.0), (4167, 100.0), (8333, 200.0), (15_000, 360.0)] {
        assert!(
            close(FORWARD.k_at(update, 15_000), k, 0.02),
            "update {update}"
        );
    }
    // A smaller run keeps the proportions: K_w at 100/360 of it.
    assert!(close(FORWARD.k_at(500, 1800), 100.0, 1e-9));
}

#[test]
fn permanent_tilt_keeps_theta_init() {
    for sigma in [1.0, 0.5, 0.0] {
        assert_eq!(theta(0.1, sigma, true), 0.1);
    }
    assert_eq!(theta(0.1, 0.0, false), 0.0);
}

#[test]
fn tilt_coefficient_and_effective_angle_by_command_direction() {
    let (init, back) = (5f64.to_radians(), 3f64.to_radians());
    let th = init; // full assistance
    let eff = |vx: f64, vy: f64| {
        let u = sagittal_alignment(vx, vy);
        theta_eff(th, tilt_coefficient(u, init, back)).to_degrees()
    };
    // forward: θ_init; backward: −θ_back; lateral and stationary: 0.
    assert!(close(eff(1.0, 0.0), 5.0, 1e-9));
    assert!(close(eff(-0.7, 0.0), -3.0, 1e-9));
    assert!(close(eff(0.0, 0.5), 0.0, 1e-12));
    assert!(close(eff(0.0, 0.0), 0.0, 1e-12));
    // diagonal: sin θ_eff = sin θ_init · cos 45°.
    let d = eff(0.5, 0.5);
    assert!(close(
        d.to_radians().sin(),
        init.sin() * FRAC_PI_4.cos(),
        1e-12
    ));
    // a(u) itself: ρ = sin 3° / sin 5°.
    let rho = back.sin() / init.sin();
    assert!(close(tilt_coefficient(-1.0, init, back), -rho, 1e-12));
    assert!(close(tilt_coefficient(-0.5, init, back), -0.5 * rho, 1e-12));
    assert!(close(tilt_coefficient(0.3, init, back), 0.3, 1e-12));
    // θ_init = 0 (the tilt sweep's 0° arm): no field and no 0/0.
    assert_eq!(theta_eff(0.0, tilt_coefficient(-1.0, 0.0, back)), 0.0);
}

#[test]
fn tilted_gravity_keeps_its_magnitude_and_points_downhill() {
    for (deg, fwd) in [
        (5.0f64, [1.0f32, 0.0]),
        (-3.0, [0.6, 0.8]),
        (8.0, [0.0, -1.0]),
    ] {
        let g = sim::tilted_gravity(deg.to_radians() as f32, fwd);
        let norm = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        assert!(close(norm, 9.81, 1e-5), "‖g̃‖ = {norm}");
        let s = 9.81 * deg.to_radians().sin();
        assert!(close(g[0], s * fwd[0] as f64, 1e-5));
        assert!(close(g[1], s * fwd[1] as f64, 1e-5));
        assert!(close(g[2], -9.81 * deg.to_radians().cos(), 1e-5));
    }
}

#[test]
fn command_sectors_and_yaw_range() {
    assert!(close(sector_half_width(0.0), FRAC_PI_4, 1e-15));
    assert!(close(sector_half_width(0.5), 3.0 * PI / 8.0, 1e-15));
    assert!(close(sector_half_width(1.0), FRAC_PI_2, 1e-15));
    assert!(close(yaw_range(0.0, 0.8), 0.0, 1e-15));
    assert!(close(yaw_range(0.25, 0.8), 0.2, 1e-15));
    assert!(close(yaw_range(1.0, 0.8), 0.8, 1e-15));
    // 45° sectors: forward ±45° and backward ±45° in, lateral out.
    let w = sector_half_width(0.0);
    assert!(in_sectors(0.0, w) && in_sectors(0.7, w) && in_sectors(PI, w) && in_sectors(-2.5, w));
    assert!(!in_sectors(FRAC_PI_2, w) && !in_sectors(-1.2, w));
    // At β = 1 every heading is admissible.
    assert!(in_sectors(FRAC_PI_2, sector_half_width(1.0)));
}

#[test]
fn dead_zones() {
    assert_eq!(dead_zone([0.05, 0.05, 0.04]), [0.0, 0.0, 0.0]);
    assert_eq!(dead_zone([0.08, 0.08, 0.06]), [0.08, 0.08, 0.06]);
}

#[test]
fn stand_still_boost_switches_on_near_zero_commands() {
    assert_eq!(stand_still_boost([0.0, 0.0, 0.0]), 2.0);
    assert_eq!(stand_still_boost([0.05, 0.05, 0.04]), 2.0);
    assert_eq!(stand_still_boost([0.1, 0.0, 0.0]), 1.0);
    assert_eq!(stand_still_boost([0.0, 0.0, 0.05]), 1.0);
}

/// A constructed state with two joints of each group.
struct Fixture {
    q: Vec<f32>,
    qd: Vec<f32>,
    qd_prev: Vec<f32>,
    tau: Vec<f32>,
    a: Vec<f32>,
    a_prev: Vec<f32>,
    q0: Vec<f32>,
    limits: Vec<(f32, f32)>,
    groups: Vec<JointGroup>,
    force: Vec<f64>,
    exempt: Vec<bool>,
}

fn fixture() -> Fixture {
    Fixture {
        // other, arm, waist, hip roll/yaw
        q: vec![0.5, 0.3, -0.1, 0.2],
        qd: vec![2.0, -1.0, 0.5, 0.0],
        qd_prev: vec![1.0, -1.0, 0.0, 0.5],
        tau: vec![10.0, 4.0, -2.0, 3.0],
        a: vec![0.4, 0.0, -0.2, 0.1],
        a_prev: vec![0.0, 0.0, 0.0, 0.0],
        q0: vec![0.0, 0.1, 0.0, 0.0],
        limits: vec![(-1.0, 0.4), (-1.0, 1.0), (-0.05, 1.0), (-1.0, 1.0)],
        groups: vec![
            JointGroup::Other,
            JointGroup::Arm,
            JointGroup::Waist,
            JointGroup::HipRollYaw,
        ],
        force: vec![0.5, 2.0, 30.0, 100.0],
        exempt: vec![false, false, false, true],
    }
}

fn state<'a>(f: &'a Fixture, cmd: [f64; 3]) -> StepState<'a> {
    StepState {
        cmd,
        lin_vel_yaw: [0.8, 0.1, 0.0],
        ang_vel_body: [0.2, -0.1, 0.3],
        yaw_rate: 0.1,
        gravity_body: [0.1, -0.2, -0.97],
        q: &f.q,
        qd: &f.qd,
        qd_prev: &f.qd_prev,
        tau: &f.tau,
        action: &f.a,
        action_prev: &f.a_prev,
        q_default: &f.q0,
        limits: &f.limits,
        groups: &f.groups,
        body_force: &f.force,
        contact_exempt: &f.exempt,
        feet_contact: [true, false],
        feet_mode_time: [0.3, 0.12],
        clock_phase: None,
        terminated: false,
        dt: 0.02,
    }
}

#[test]
fn each_baseline_term_on_a_constructed_state() {
    let f = fixture();
    let s = state(&f, [1.0, 0.0, 0.3]);
    let t = base_terms(&s);
    // 1: exp(−((1 − 0.8)² + (0 − 0.1)²)/0.25)
    assert!(close(t[0], (-(0.04 + 0.01) / 0.25f64).exp(), 1e-12));
    // 2: exp(−(0.3 − 0.1)²/0.25)
    assert!(close(t[1], (-0.04 / 0.25f64).exp(), 1e-12));
    assert_eq!(t[2], 1.0);
    assert!(close(t[3], 0.04 + 0.01, 1e-12));
    assert!(close(t[4], 0.01 + 0.04, 1e-12));
    assert!(close(t[5], 4.0 + 1.0 + 0.25, 1e-12));
    // 7: ((2−1)/0.02)² + 0 + (0.5/0.02)² + (−0.5/0.02)²
    assert!(close(t[6], 2500.0 + 625.0 + 625.0, 1e-6));
    // 8: κ = 1: 0.16 + 0.04 + 0.01
    assert!(close(t[7], 0.21, 1e-6));
    // 9: joint 0 above 0.4 by 0.1; joint 2 below −0.05 by 0.05
    assert!(close(t[8], 0.1 + 0.05, 1e-6));
    // 10: Σ |τ||q̇| = 20 + 4 + 1 + 0
    assert!(close(t[9], 25.0, 1e-9));
    // 11–13: |0.3 − 0.1|, |−0.1|, |0.2|, each × κ = 1
    assert!(close(t[10], 0.2, 1e-6));
    assert!(close(t[11], 0.1, 1e-6));
    assert!(close(t[12], 0.2, 1e-6));
    // 14: bodies over 1 N, ankle (index 3) exempt: 2.0 and 30.0
    assert_eq!(t[13], 2.0);
    // Terminated: no alive bonus.
    let mut dead = state(&f, [1.0, 0.0, 0.3]);
    dead.terminated = true;
    assert_eq!(base_terms(&dead)[2], 0.0);
    // Under a near-zero command κ = 2 doubles terms 8 and 11–13 only.
    let still = base_terms(&state(&f, [0.0, 0.0, 0.0]));
    for i in [7, 10, 11, 12] {
        assert!(close(still[i], 2.0 * t[i], 1e-9), "term {}", i + 1);
    }
    assert!(close(still[5], t[5], 1e-12));
}

#[test]
fn the_reward_is_dt_times_the_weighted_sum() {
    let f = fixture();
    let s = state(&f, [1.0, 0.0, 0.3]);
    let t = base_terms(&s);
    let (r, parts) = reward(&s, &PdwSettings::default(), &GaitShaping::default());
    let want: f64 = BASE_TERMS
        .iter()
        .zip(&t)
        .map(|(term, v)| 0.02 * term.weight * v)
        .sum();
    assert!(close(r, want, 1e-12));
    assert!(close(parts[0], 0.02 * t[0], 1e-12));
    assert!(close(parts[9], 0.02 * -2e-5 * 25.0, 1e-15));
    assert_eq!(term_names()[16], "bilateral_flight");
    assert_eq!(term_names()[17], "feet_air_time");
    assert_eq!(
        parts[17], 0.0,
        "the gait term is off unless a scale sets it"
    );
    // The tracking kernel the walking criterion reads is term 1, by name.
    assert_eq!(BASE_TERMS[LIN_VEL_TRACKING].name, "lin_vel_tracking");
    assert_eq!(t[LIN_VEL_TRACKING], (BASE_TERMS[0].f)(&s));
}

fn pdw(sigma: f64, relative: bool) -> PdwSettings {
    PdwSettings {
        sigma,
        pw_weight: 5e-4,
        vb_weight: 0.3,
        vb_v_min: 0.05,
        vb_cap: if relative { 1.2 } else { 1.0 },
        vb_cap_relative: relative,
        air_weight: 1.0,
        air_v_thr: 1.0,
    }
}

#[test]
fn pdw_terms_on_a_constructed_state() {
    let f = fixture();
    let s = state(&f, [0.8, 0.0, 0.0]);
    let [pw, vb, air] = pdw_terms(&s, &pdw(0.5, false));
    // r^PW = −w σ Σ [τ q̇]₊ = −5e-4 · 0.5 · (20 + 0 + 0 + 0); joint 1: −4, joint 2: −1.
    assert!(close(pw, -5e-4 * 0.5 * 20.0, 1e-12));
    // v · ĉ = 0.8 in [0.05, 1.0].
    assert!(close(vb, 0.3 * 0.5, 1e-12));
    // One foot down: no flight.
    assert_eq!(air, 0.0);
    let mut flying = state(&f, [0.8, 0.0, 0.0]);
    flying.feet_contact = [false, false];
    assert!(close(pdw_terms(&flying, &pdw(0.5, false))[2], -0.5, 1e-12));
    // Only under s* < v_thr.
    let mut fast = state(&f, [1.2, 0.0, 0.0]);
    fast.feet_contact = [false, false];
    assert_eq!(pdw_terms(&fast, &pdw(0.5, false))[2], 0.0);
}

#[test]
fn velocity_band_edges() {
    let f = fixture();
    let band = |v: f64, cmd: [f64; 3], relative: bool| {
        let mut s = state(&f, cmd);
        s.lin_vel_yaw = [v, 0.0, 0.0];
        pdw_terms(&s, &pdw(1.0, relative))[1]
    };
    // Forward study: [0.05, 1.0] absolute.
    assert_eq!(band(0.05, [0.5, 0.0, 0.0], false), 0.3);
    assert_eq!(band(0.049, [0.5, 0.0, 0.0], false), 0.0);
    assert_eq!(band(1.0, [1.5, 0.0, 0.0], false), 0.3);
    assert_eq!(band(1.001, [1.5, 0.0, 0.0], false), 0.0);
    assert_eq!(band(-0.5, [0.5, 0.0, 0.0], false), 0.0);
    // Omnidirectional: [0.05, 1.2 s*].
    assert_eq!(band(0.6, [0.5, 0.0, 0.0], true), 0.3);
    assert_eq!(band(0.61, [0.5, 0.0, 0.0], true), 0.0);
    // Projection on the command direction: backward command, backward motion.
    assert_eq!(band(-0.5, [-0.5, 0.0, 0.0], true), 0.3);
    // Stationary commands are excluded.
    assert_eq!(band(0.06, [0.0, 0.0, 0.0], false), 0.0);
}

#[test]
fn pdw_terms_vanish_once_sigma_is_zero() {
    let f = fixture();
    let mut s = state(&f, [0.5, 0.0, 0.0]);
    s.feet_contact = [false, false];
    let sigma = FORWARD.sigma(200.0);
    assert_eq!(sigma, 0.0);
    for v in pdw_terms(&s, &pdw(sigma, false)) {
        assert_eq!(v, 0.0);
    }
    // … and are live before K_t.
    assert!(
        pdw_terms(&s, &pdw(FORWARD.sigma(150.0), false))
            .iter()
            .all(|v| *v != 0.0)
    );
}

#[test]
fn episode_cot_split_and_gait_symmetry() {
    let mut e = locomotion::EpisodeSummary {
        env: 0,
        steps: 1000,
        terminated: false,
        command: [1.0, 0.0, 0.0],
        distance: 10.0,
        displacement: 9.5,
        mean_speed: 0.5,
        tracking_error_x: 0.1,
        tracking_error_xy: 0.1,
        tracking_error_yaw: 0.0,
        progress: 9.8,
        commanded_distance: 20.0,
        work_pos: 300.0,
        work_neg: 200.0,
        step_events: 30,
        stance_mean: [0.4, 0.2],
        stance_count: [20, 40],
        episode_return: 0.0,
        tracking_kernel: 0.9,
        group_work_pos: [20.0, 50.0, 130.0],
        phase: Default::default(),
    };
    // Shares within the three sagittal groups (Sec. IV-D), summing to 100 %.
    let shares = e.group_work_shares().unwrap();
    assert!(close(shares[0], 10.0, 1e-12) && close(shares[1], 25.0, 1e-12));
    assert!(close(shares.iter().sum::<f64>(), 100.0, 1e-12));
    // CoT = (W⁺ + W⁻)/(m g d) with m = 33.34 kg, g = 9.81 (Sec. IV-D).
    let mgd = 33.34 * 9.81 * 10.0;
    assert!(close(e.cot().unwrap(), 500.0 / mgd, 1e-12));
    let (p, n) = e.cot_split().unwrap();
    assert!(close(p, 300.0 / mgd, 1e-12) && close(n, 200.0 / mgd, 1e-12));
    assert!(close(p + n, e.cot().unwrap(), 1e-12));
    assert!(close(e.gait_symmetry().unwrap(), 0.5, 1e-12));
    // W⁺ / (W⁺ + W⁻), whatever the distance; undefined without work.
    assert!(close(e.positive_work_ratio().unwrap(), 0.6, 1e-12));
    // Under 0.5 m the episode is excluded from CoT.
    e.distance = 0.49;
    assert!(e.cot().is_none() && e.cot_split().is_none());
    // A foot that never touched down: symmetry 0; neither: undefined.
    e.stance_mean = [0.0, 0.3];
    assert_eq!(e.gait_symmetry(), Some(0.0));
    e.stance_mean = [0.0, 0.0];
    assert_eq!(e.gait_symmetry(), None);
    (e.work_pos, e.work_neg) = (0.0, 0.0);
    assert_eq!(e.positive_work_ratio(), None);
}

#[test]
fn direction_bins_of_the_omni_protocol_reproduce_the_papers_proportions() {
    use locomotion::command::{self, CommandContext, direction_bin};
    use rand::SeedableRng;
    // Hand-placed commands.
    assert_eq!(direction_bin([0.2, 0.1, 0.5]), None); // spin
    assert_eq!(direction_bin([0.0, 0.0, 0.0]), None); // stand
    assert_eq!(direction_bin([1.0, 0.5, 0.0]), Some("forward")); // 26.6°
    assert_eq!(direction_bin([1.0, 0.7, 0.0]), Some("lateral")); // 35° > 33°
    assert_eq!(direction_bin([-0.6, -0.2, 0.1]), Some("backward"));
    assert_eq!(direction_bin([0.0, -0.6, 0.0]), Some("lateral"));
    assert_eq!(direction_bin([1.0, 0.0, -0.4]), Some("walk_turn"));
    // Over the deployment distribution, App. F's 2000 episodes per seed
    // split 122 spin/stand, 1183 walk_turn and 368 / 55 / 272.
    let ctx = CommandContext {
        set: locomotion::spec::CommandSet::Omni,
        curriculum: false,
        beta: 1.0,
        speed_range: [0.0, 0.0],
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let n = 40_000;
    let mut counts = std::collections::BTreeMap::new();
    for _ in 0..n {
        let bin = direction_bin(command::sample(&mut rng, &ctx)).unwrap_or("excluded");
        *counts.entry(bin).or_insert(0usize) += 1;
    }
    let per2000 = |k: &str| 2000.0 * counts.get(k).copied().unwrap_or(0) as f64 / n as f64;
    for (bin, paper, tol) in [
        ("excluded", 122.0, 15.0),
        ("walk_turn", 1183.0, 20.0),
        ("forward", 368.0, 15.0),
        ("backward", 55.0, 10.0),
        ("lateral", 272.0, 15.0),
    ] {
        let got = per2000(bin);
        assert!(
            (got - paper).abs() < tol,
            "{bin}: {got:.0} per 2000, paper {paper}"
        );
    }
}

/// Isaac Lab's `feet_air_time_positive_biped`: in single stance the shorter
/// of the two mode times, capped; nothing in double stance or flight, nor
/// under a command in the translational dead zone; × Δt in the reward.
#[test]
fn the_gait_term_rewards_single_stance_up_to_its_cap() {
    let f = fixture();
    let g = GaitShaping {
        weight: 0.75,
        threshold: 0.4,
        ..GaitShaping::default()
    };
    // Left in stance for 0.3 s, right swinging for 0.12 s: min 0.12.
    let s = state(&f, [1.0, 0.0, 0.3]);
    assert!(close(feet_air_time(&s, &g), 0.75 * 0.12, 1e-12));
    let (_, parts) = reward(&s, &PdwSettings::default(), &g);
    assert!(close(parts[17], 0.02 * 0.75 * 0.12, 1e-15));
    // Both mode times past the cap: the cap.
    let mut long = state(&f, [0.0, -0.5, 0.0]);
    long.feet_mode_time = [0.9, 0.6];
    assert!(close(feet_air_time(&long, &g), 0.75 * 0.4, 1e-12));
    // Double stance, flight, a stand or spin command, weight 0: nothing.
    let mut double = state(&f, [1.0, 0.0, 0.0]);
    double.feet_contact = [true, true];
    let mut flight = state(&f, [1.0, 0.0, 0.0]);
    flight.feet_contact = [false, false];
    let spin = state(&f, [0.05, 0.05, 0.5]);
    for s in [&double, &flight, &spin] {
        assert_eq!(feet_air_time(s, &g), 0.0);
    }
    assert_eq!(feet_air_time(&s, &GaitShaping::default()), 0.0);
}

/// unitree_rl_gym's G1 `contact` term: per leg, 1 when its contact matches
/// its clock phase (stance while φ < 0.55, the right leg half a period
/// behind the left), × w, × Δt in the reward; nothing without a clock.
#[test]
fn the_clock_contact_term_counts_the_feet_that_keep_to_their_phase() {
    let f = fixture();
    let g = GaitShaping {
        clock_period: 0.8,
        contact_weight: 0.18,
        ..GaitShaping::default()
    };
    assert_eq!(g.clock_phase(0.2), Some(0.25));
    assert!(close(g.clock_phase(1.0).unwrap(), 0.25, 1e-12));
    assert_eq!(GaitShaping::default().clock_phase(0.2), None);
    // φ = 0.25: left in stance (0.25 < 0.55), right in swing (0.75).
    let mut s = state(&f, [1.0, 0.0, 0.0]);
    s.clock_phase = Some(0.25);
    for (feet, kept) in [
        ([true, false], 2.0),
        ([true, true], 1.0),
        ([false, false], 1.0),
        ([false, true], 0.0),
    ] {
        s.feet_contact = feet;
        assert!(close(gait_contact(&s, &g), 0.18 * kept, 1e-12), "{feet:?}");
    }
    // φ = 0.5: both legs in stance (left 0.5, right 0.0).
    s.clock_phase = Some(0.5);
    s.feet_contact = [true, true];
    assert!(close(gait_contact(&s, &g), 0.36, 1e-12));
    let (_, parts) = reward(&s, &PdwSettings::default(), &g);
    assert!(close(parts[18], 0.02 * 0.36, 1e-15));
    assert_eq!(term_names()[18], "gait_contact");
    s.clock_phase = None;
    assert_eq!(gait_contact(&s, &g), 0.0);
}
