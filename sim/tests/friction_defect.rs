use sim::{Env, Model, Randomization, Robot, RobotDescription, SimConfig};
use std::sync::Arc;
fn leg(side: &str, y: f64, three: bool) -> String {
    let cols = if three {
        format!(
            r#"
[[collider]]
name = "{side}_c1"
link = "{side}_foot"
shape = "capsule"
from = [0.1, -0.026, -0.21]
to = [0.05, -0.027, -0.21]
radius = 0.01
[[collider]]
name = "{side}_c2"
link = "{side}_foot"
shape = "capsule"
from = [-0.045, 0.0, -0.2]
to = [0.12, 0.0, -0.2]
radius = 0.02
[[collider]]
name = "{side}_c3"
link = "{side}_foot"
shape = "capsule"
from = [0.1, 0.026, -0.21]
to = [0.05, 0.026, -0.21]
radius = 0.01
"#
        )
    } else {
        format!(
            r#"
[[collider]]
name = "{side}_c2"
link = "{side}_foot"
shape = "capsule"
from = [-0.045, 0.0, -0.2]
to = [0.12, 0.0, -0.2]
radius = 0.02
"#
        )
    };
    format!(
        r#"
[[link]]
name = "{side}_shank"
mass = 2.0
com = [0.0, 0.0, -0.15]
inertia = [0.01, 0.01, 0.001, 0.0, 0.0, 0.0]
[[joint]]
name = "{side}_hip"
parent = "body"
child = "{side}_shank"
xyz = [0.0, {y}, -0.05]
rpy = [0.0, 0.0, 0.0]
axis = [0.0, 1.0, 0.0]
lower = -1.0
upper = 1.0
effort = 1000.0
velocity = 100.0
armature = 0.01
kp = 500.0
kd = 10.0
[[link]]
name = "{side}_foot"
mass = 1.0
com = [0.0, 0.0, -0.1]
inertia = [0.001, 0.001, 0.001, 0.0, 0.0, 0.0]
[[joint]]
name = "{side}_ankle"
parent = "{side}_shank"
child = "{side}_foot"
xyz = [0.0, 0.0, -0.3]
rpy = [0.0, 0.0, 0.0]
axis = [0.0, 1.0, 0.0]
lower = -1.0
upper = 1.0
effort = 1000.0
velocity = 100.0
armature = 0.01
kp = 500.0
kd = 10.0
{cols}"#
    )
}
fn robot(three: bool, ang: f64) -> Robot {
    let mut text = String::from(
        r#"
name = "legs"
root = "body"
feet = ["l_foot", "r_foot"]
[[link]]
name = "body"
mass = 30.0
com = [0.0, 0.0, 0.0]
inertia = [0.5, 0.5, 0.5, 0.0, 0.0, 0.0]
"#,
    );
    text += &leg("l", 0.1, three);
    text += &leg("r", -0.1, three);
    text += if three {
        "[contacts]\nfloor = [\"l_c1\", \"l_c2\", \"l_c3\", \"r_c1\", \"r_c2\", \"r_c3\"]\n"
    } else {
        "[contacts]\nfloor = [\"l_c2\", \"r_c2\"]\n"
    };
    text += "[pose.home]\nbase_height = BH\n[pose.home.joints]\nl_hip = ANG\nr_hip = ANG\nl_ankle = NEG\nr_ankle = NEG\n";
    let bh = 0.27 + 0.3 * ang.cos() + 0.0005;
    let text = text
        .replace("BH", &format!("{bh}"))
        .replace("NEG", &format!("{}", -ang))
        .replace("ANG", &format!("{ang}"));
    Robot::full(RobotDescription::from_toml_str(&text).unwrap())
}
/// A known defect, kept runnable (`cargo test -p sim --test friction_defect -- --ignored`):
/// a two-legged probe (body, shank, foot with the G1's three foot capsules per
/// leg, PD at every joint) holds on a 5° tilt with straight legs, but with
/// hips and ankles bent by 0.3 rad it slides (~0.75 m in 1 s) and collapses,
/// although the same pose holds at 0°. The G1 shows the same sliding.
#[test]
#[ignore = "known defect: bent multibody legs slide under a small tangential load"]
fn bent_legs_hold_on_a_small_tilt() {
    for (three, ang) in [(true, 0.0), (true, 0.3)] {
        let model = Arc::new(Model::resolve(&robot(three, ang)).unwrap());
        let tq: Vec<f32> = model.actuators.iter().map(|a| a.default_q as f32).collect();
        let mut e = Env::new(model, SimConfig::default(), Randomization::none(), 0, 0).unwrap();
        for _ in 0..10 {
            e.step(&tq).unwrap();
        }
        e.set_gravity(sim::tilted_gravity(5f32.to_radians(), [1.0, 0.0]));
        let x0 = e.frame().base_pos[0];
        for _ in 0..50 {
            e.step(&tq).unwrap();
        }
        let dx = e.frame().base_pos[0] - x0;
        assert!(
            dx.abs() < 0.02,
            "legs bent {ang} rad: the body slid {dx:.3} m in 1 s on a 5° tilt"
        );
    }
}
