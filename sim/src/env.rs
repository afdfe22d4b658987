//! One simulated environment: the robot on a flat floor in its own world,
//! driven by explicit PD, with its own gravity field and random stream.
//!
//! The environment owns what every engine shares (the model, the settings,
//! the random draws, the push schedule, the sensor frame); the physics is
//! either rapier's ([`crate::rapier_world`]) or, for robots held in the
//! sagittal plane, the planar engine's ([`crate::planar`]).

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::Vector;

use crate::error::SimError;
use crate::math::{Inertial, V3};
use crate::model::Model;
use crate::planar::PlanarWorld;
use crate::rapier_world::RapierWorld;
use crate::robot::RootMode;
use crate::sensor::SensorFrame;

/// Nominal gravity magnitude [m/s²] (tab:impl_sim, deployment gravity (0, 0, −9.81)).
pub const G: f32 = 9.81;

/// The contact solver's schedule per physics step, the same in both
/// engines: projected Gauss–Seidel sweeps of the biased pass (whose
/// velocities move the positions) and of the relax pass (whose velocities
/// are kept), friction solved in both. rapier's defaults are one sweep of
/// each with friction in the relax pass only; at those the engines' walking
/// gaits at 1.0 m/s disagreed by up to 4.3 % in CoT and 7.1 % in step events
/// (`pdwlab bench engines` on four laptop policies, December 2026), because
/// an unconverged solve depends on the order of its rows, and the two
/// engines order them differently.
pub(crate) const BIASED_SWEEPS: usize = 4;
pub(crate) const RELAX_SWEEPS: usize = 2;

/// Solver and timing settings shared by every environment of a batch.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    /// Physics step [s] (tab:impl_sim: 0.005).
    pub physics_dt: f32,
    /// Physics steps per control step (tab:impl_sim: 4, so Δt = 0.02 s).
    pub decimation: usize,
    /// rapier solver iterations (substeps) per physics step. The planar
    /// engine runs its own fixed Gauss–Seidel sweeps (`planar.rs`).
    pub solver_iterations: usize,
    /// Multiplies every joint's Kp and Kd (1 = the description's gains).
    pub gain_scale: f32,
    /// Vertical foot force above which a foot counts as in contact [N].
    pub contact_threshold: f32,
    /// Whether joint position limits are enforced by the solver.
    pub joint_limits: bool,
    /// Whether rapier linearises the Coriolis and gyroscopic forces into a
    /// second mass matrix (its default) instead of taking them explicitly,
    /// as MuJoCo's `implicitfast` integrator does. Explicit halves the
    /// mass-matrix work of a step; PD damping and armature stay implicit
    /// either way, and every physics test passes with it (issue 2). The
    /// planar engine always takes them explicitly.
    pub implicit_coriolis: bool,
    /// Which engine steps the physics.
    pub engine: Engine,
}

/// The physics engine of an environment (in a study file: `"auto"`,
/// `"rapier"` or `"planar"`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Engine {
    /// The planar engine for a robot it can simulate (root in the sagittal
    /// plane, every joint about y, no self-collisions), rapier otherwise.
    #[default]
    Auto,
    /// rapier3d multibodies, for every robot.
    Rapier,
    /// The sagittal-plane engine; building an environment of a robot it
    /// cannot simulate is an error that says why.
    Planar,
}

impl std::str::FromStr for Engine {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        match s {
            "auto" => Ok(Engine::Auto),
            "rapier" => Ok(Engine::Rapier),
            "planar" => Ok(Engine::Planar),
            other => Err(SimError::invalid(
                "engine",
                format!("unknown engine `{other}` (auto, rapier, planar)"),
            )),
        }
    }
}

impl Engine {
    /// The engine `self` picks for `model`: never `Auto`.
    pub fn resolve(self, model: &Model) -> Engine {
        match self {
            Engine::Auto if PlanarWorld::unsupported(model).is_none() => Engine::Planar,
            Engine::Auto => Engine::Rapier,
            other => other,
        }
    }

    /// Whether `self` can step `model`: only the planar engine is picky.
    /// The error names the field `engine` and the reason.
    pub fn check(self, model: &Model) -> Result<(), SimError> {
        match (self, PlanarWorld::unsupported(model)) {
            (Engine::Planar, Some(why)) => Err(SimError::invalid(
                "engine",
                format!("`{}` cannot use the planar engine: {why}", model.name),
            )),
            _ => Ok(()),
        }
    }

    /// Its name, as `FromStr` reads it.
    pub fn name(self) -> &'static str {
        match self {
            Engine::Auto => "auto",
            Engine::Rapier => "rapier",
            Engine::Planar => "planar",
        }
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            physics_dt: 0.005,
            decimation: 4,
            solver_iterations: 1,
            gain_scale: 1.0,
            contact_threshold: 1.0,
            joint_limits: true,
            implicit_coriolis: false,
            engine: Engine::Auto,
        }
    }
}

impl SimConfig {
    /// Control period Δt [s].
    pub fn control_dt(&self) -> f32 {
        self.physics_dt * self.decimation as f32
    }

    fn validate(&self) -> Result<(), SimError> {
        if !(self.physics_dt > 0.0 && self.physics_dt.is_finite()) {
            return Err(SimError::invalid(
                "physics_dt",
                "must be a positive number of seconds",
            ));
        }
        if self.decimation == 0 {
            return Err(SimError::invalid("decimation", "must be at least 1"));
        }
        if self.solver_iterations == 0 {
            return Err(SimError::invalid("solver_iterations", "must be at least 1"));
        }
        if !(self.gain_scale > 0.0 && self.gain_scale.is_finite()) {
            return Err(SimError::invalid("gain_scale", "must be positive"));
        }
        Ok(())
    }
}

/// Domain randomisation, drawn per environment from its seed (tab:impl_sim).
#[derive(Clone, Debug, PartialEq)]
pub struct Randomization {
    /// Friction coefficient per body, sampled uniformly (multiplied with the floor's 1.0).
    pub friction: (f32, f32),
    /// Mass added to the torso link [kg], sampled uniformly.
    pub torso_added_mass: (f32, f32),
    /// Seconds between base-velocity pushes (0 = no pushes).
    pub push_interval: f32,
    /// Push magnitude: Δv ~ U(±push_velocity) in world x and y [m/s].
    pub push_velocity: f32,
    /// Reset base position offset: U(±reset_xy) in x and y [m].
    pub reset_xy: f32,
    /// Reset yaw uniform in [−π, π).
    pub reset_yaw: bool,
    /// Reset joint velocities U(±reset_joint_velocity) [rad/s].
    pub reset_joint_velocity: f32,
}

impl Randomization {
    /// The paper's ranges (tab:impl_sim).
    pub fn paper() -> Self {
        Randomization {
            friction: (0.3, 1.0),
            torso_added_mass: (-1.0, 3.0),
            push_interval: 5.0,
            push_velocity: 0.5,
            reset_xy: 0.5,
            reset_yaw: true,
            reset_joint_velocity: 1.0,
        }
    }

    /// Nothing random: friction 1, nominal mass, no pushes, exact default pose.
    pub fn none() -> Self {
        Randomization {
            friction: (1.0, 1.0),
            torso_added_mass: (0.0, 0.0),
            push_interval: 0.0,
            push_velocity: 0.0,
            reset_xy: 0.0,
            reset_yaw: false,
            reset_joint_velocity: 0.0,
        }
    }
}

fn uniform(rng: &mut ChaCha8Rng, (lo, hi): (f32, f32)) -> f32 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

/// The gravity field an environment feels: direction and magnitude of g̃.
/// The collision geometry stays flat whatever it is.
pub fn tilted_gravity(theta_eff: f32, forward_world: [f32; 2]) -> V3 {
    // Sec. III-B: g̃ = g sin θ_eff e_x^W − g cos θ_eff e_z^W, with e_x^W the
    // yaw-aligned forward direction in the world frame.
    let (s, c) = theta_eff.sin_cos();
    [
        (G * s * forward_world[0]) as f64,
        (G * s * forward_world[1]) as f64,
        (-G * c) as f64,
    ]
}

/// What the environment's random stream chose for one body before the
/// engine is built: its inertial (torso added mass applied) and friction.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BodySetup {
    pub inertial: Inertial,
    pub friction: f32,
}

/// One environment's physics.
enum World {
    Rapier(Box<RapierWorld>),
    Planar(Box<PlanarWorld>),
}

/// One environment.
pub struct Env {
    model: Arc<Model>,
    config: SimConfig,
    randomization: Randomization,
    engine: Engine,
    world: World,
    rng: ChaCha8Rng,
    gravity: Vector,
    time: f32,
    next_push: f32,
    frame: SensorFrame,
}

impl Env {
    /// Builds an environment in the default pose. `seed` and `stream` pick
    /// its random stream (a batch gives each environment its own stream).
    pub fn new(
        model: Arc<Model>,
        config: SimConfig,
        randomization: Randomization,
        seed: u64,
        stream: u64,
    ) -> Result<Env, SimError> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        // Per body, in body order: the torso's added mass, then friction
        // (the order the draws have always had, so seeds keep their meaning).
        let mut setup = Vec::with_capacity(model.bodies.len());
        for (bi, b) in model.bodies.iter().enumerate() {
            let mut inertial = b.inertial;
            if let Some((tb, torso)) = &model.torso
                && *tb == bi
            {
                let dm = uniform(&mut rng, randomization.torso_added_mass) as f64;
                if dm != 0.0 {
                    inertial = with_added_mass(inertial, torso, dm);
                }
            }
            let friction = uniform(&mut rng, randomization.friction);
            setup.push(BodySetup { inertial, friction });
        }
        let engine = config.engine.resolve(&model);
        let world = match engine {
            Engine::Planar => World::Planar(Box::new(PlanarWorld::new(&model, &config, &setup)?)),
            _ => World::Rapier(Box::new(RapierWorld::new(&model, &config, &setup)?)),
        };
        let n = model.actuators.len();
        let mut env = Env {
            frame: SensorFrame::new(n, model.bodies.len(), model.feet.len()),
            model,
            config,
            randomization,
            engine,
            world,
            rng,
            gravity: Vector::new(0.0, 0.0, -G),
            time: 0.0,
            next_push: 0.0,
        };
        env.reset();
        Ok(env)
    }

    /// Number of actuated joints.
    pub fn num_actuators(&self) -> usize {
        self.model.actuators.len()
    }

    /// The model this environment simulates.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Simulation settings.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The engine stepping this environment (`Auto` resolved).
    pub fn engine(&self) -> Engine {
        self.engine
    }

    /// Seconds since the last reset.
    pub fn time(&self) -> f32 {
        self.time
    }

    /// Puts the robot back in the default pose, with the randomised reset of
    /// base position, yaw and joint velocities, and nominal gravity.
    pub fn reset(&mut self) {
        let r = &self.randomization;
        let (dx, dy, yaw) = match self.model.root {
            RootMode::Free => (
                uniform(&mut self.rng, (-r.reset_xy, r.reset_xy)),
                uniform(&mut self.rng, (-r.reset_xy, r.reset_xy)),
                if r.reset_yaw {
                    uniform(&mut self.rng, (-std::f32::consts::PI, std::f32::consts::PI))
                } else {
                    0.0
                },
            ),
            RootMode::Sagittal => (uniform(&mut self.rng, (-r.reset_xy, r.reset_xy)), 0.0, 0.0),
            RootMode::Fixed => (0.0, 0.0, 0.0),
        };
        let jv = r.reset_joint_velocity;
        let joint_vel: Vec<f32> = (0..self.model.actuators.len())
            .map(|_| uniform(&mut self.rng, (-jv, jv)))
            .collect();
        match &mut self.world {
            World::Rapier(w) => w.reset(dx, dy, yaw, &joint_vel),
            World::Planar(w) => w.reset(dx, &joint_vel),
        }
        self.gravity = Vector::new(0.0, 0.0, -G);
        self.time = 0.0;
        self.next_push = self.randomization.push_interval;
        self.read_sensors(true);
    }

    /// Sets the gravity field g̃ this environment feels (world frame, m/s²).
    /// It is applied as the per-link force m_i (g̃ − g0) of Sec. III-B, with
    /// no torque; the world's own gravity stays g0.
    pub fn set_gravity(&mut self, g: V3) {
        self.gravity = Vector::new(g[0] as f32, g[1] as f32, g[2] as f32);
    }

    /// The gravity field in force.
    pub fn gravity(&self) -> V3 {
        [
            self.gravity.x as f64,
            self.gravity.y as f64,
            self.gravity.z as f64,
        ]
    }

    /// The force the tilted-gravity field applied in the last physics step,
    /// summed over every body [N, world]: Σ_i m_i (g̃ − g0) (Sec. III-B),
    /// read back from what the engine applied rather than recomputed.
    pub fn tilt_force_total(&self) -> V3 {
        match &self.world {
            World::Rapier(w) => w.tilt_force_total(),
            World::Planar(w) => w.tilt_force_total(),
        }
    }

    /// Adds Δv to the base's velocity (world frame; only x for a sagittal root).
    pub fn push(&mut self, dv: [f32; 2]) {
        match &mut self.world {
            World::Rapier(w) => w.push(dv),
            World::Planar(w) => w.push(dv[0]),
        }
    }

    /// Advances one control step (decimation × physics steps) holding the
    /// joint-position targets, and refreshes the sensor frame.
    pub fn step(&mut self, targets: &[f32]) -> Result<&SensorFrame, SimError> {
        let n = self.model.actuators.len();
        if targets.len() != n {
            return Err(SimError::invalid(
                "targets",
                format!("expected {n} joint targets, got {}", targets.len()),
            ));
        }
        self.frame.work_pos.fill(0.0);
        self.frame.work_neg.fill(0.0);
        // Contacts are cleared by each physics step: the frame keeps the last one's.
        let dt = self.config.physics_dt;
        for _ in 0..self.config.decimation {
            match &mut self.world {
                World::Rapier(w) => w.physics_step(targets, dt, self.gravity, &mut self.frame),
                World::Planar(w) => w.step(targets, dt, self.gravity, &mut self.frame)?,
            }
        }
        self.time += self.config.control_dt();
        if self.randomization.push_interval > 0.0 && self.time + 1e-6 >= self.next_push {
            let v = self.randomization.push_velocity;
            let dv = [
                uniform(&mut self.rng, (-v, v)),
                uniform(&mut self.rng, (-v, v)),
            ];
            self.push(dv);
            self.next_push += self.randomization.push_interval;
        }
        self.read_sensors(false);
        if !self.frame.is_finite() {
            return Err(SimError::Diverged {
                env: 0,
                what: "state",
            });
        }
        Ok(&self.frame)
    }

    fn read_sensors(&mut self, reset: bool) {
        let frame = &mut self.frame;
        match &self.world {
            World::Rapier(w) => w.read_state(frame, self.gravity),
            World::Planar(w) => w.read_state(frame, self.gravity),
        }
        if reset {
            frame.tau.fill(0.0);
            frame.work_pos.fill(0.0);
            frame.work_neg.fill(0.0);
            frame.clear_contacts();
        }
        for (fi, &b) in self.model.feet.iter().enumerate() {
            let fz = frame.body_floor_fz[b];
            frame.foot_fz[fi] = fz;
            frame.foot_contact[fi] = fz > self.config.contact_threshold;
        }
    }

    /// The latest sensor frame.
    pub fn frame(&self) -> &SensorFrame {
        &self.frame
    }

    /// World position of each foot body's origin (the ankle), left first [m].
    pub fn foot_positions(&self) -> Vec<[f32; 3]> {
        match &self.world {
            World::Rapier(w) => w.foot_positions(),
            World::Planar(w) => w.foot_positions(),
        }
    }

    /// Kinetic energy of all bodies, including joint armature, and potential
    /// energy in g0 [J]. With rapier, valid once the environment has stepped
    /// (rapier fills in world mass properties on its first step).
    pub fn energy(&self) -> (f64, f64) {
        match &self.world {
            World::Rapier(w) => w.energy(),
            World::Planar(w) => w.energy(),
        }
    }
}

/// The body's inertial with `dm` kilograms added to the torso link,
/// distributed like the torso link's own mass (Isaac Lab scales the inertia
/// in proportion when it adds base mass).
fn with_added_mass(inertial: Inertial, torso: &Inertial, dm: f64) -> Inertial {
    if torso.mass <= 0.0 {
        return inertial;
    }
    let k = dm / torso.mass;
    inertial.combined(&Inertial {
        mass: dm,
        com: torso.com,
        inertia: torso.inertia.map(|r| r.map(|x| x * k)),
    })
}
