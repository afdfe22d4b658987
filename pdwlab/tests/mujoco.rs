//! `pdwlab robot mjcf` is the robot rapier simulates: the exported G1s load
//! in MuJoCo with the same degrees of freedom and mass, stand under the
//! standing benchmark's gains where rapier stands them, and the MuJoCo side
//! of `pdwlab bench sim --mujoco` (`tools/mujoco/bench_standing.py`) runs on
//! them.
//!
//! Needs `python3` with `mujoco` (`pip install mujoco`). Where it is missing
//! the test says so and passes, unless `PDWLAB_MUJOCO_TESTS=1` (set by
//! `.ci/run`, which installs it) makes it fail instead.

mod common;

use std::path::Path;
use std::process::Command;

use common::*;
use serde_json::Value;
use sim::{Batch, Randomization, Robot, SimConfig};

/// MuJoCo's state after `seconds` at the home keyframe: degrees of freedom,
/// total mass, root height and joint angles (actuator order).
const SETTLE: &str = r#"
import json, sys, mujoco
m = mujoco.MjModel.from_xml_path(sys.argv[1])
d = mujoco.MjData(m)
mujoco.mj_resetDataKeyframe(m, d, 0)
mujoco.mj_step(m, d, nstep=int(float(sys.argv[2]) / m.opt.timestep))
q = [float(d.qpos[m.jnt_qposadr[m.actuator_trnid[a, 0]]]) for a in range(m.nu)]
print(json.dumps({"nv": m.nv, "nu": m.nu, "mass": float(m.body_mass.sum()),
                  "base_height": float(d.qpos[2]), "q": q}))
"#;

fn mujoco_missing() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import mujoco"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("PDWLAB_MUJOCO_TESTS").as_deref() != Ok("1"),
            "PDWLAB_MUJOCO_TESTS=1 but python3 cannot import mujoco"
        );
        eprintln!("skipped: python3 cannot import mujoco (pip install mujoco)");
    }
    !ok
}

fn python(args: &[&str]) -> String {
    let out = Command::new("python3")
        .args(args)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "python3 {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn exported_g1s_stand_in_mujoco_where_rapier_stands_them() {
    if mujoco_missing() {
        return;
    }
    let dir = temp_dir("mujoco");
    for name in ["g1_29dof", "g1_12dof"] {
        let xml = dir.join(format!("{name}.xml"));
        let xml = xml.to_str().unwrap();
        let (ok, _, stderr) = pdwlab_logged(
            &["robot", "mjcf", name, "--gain-scale", "5", "-o", xml],
            "warn",
        );
        assert!(ok, "{stderr}");
        let seconds = 1.0;
        let got: Value =
            serde_json::from_str(python(&["-c", SETTLE, xml, &seconds.to_string()]).trim())
                .unwrap();

        // rapier, the same robot, gains and pose, one second.
        let robot = Robot::by_name(name).unwrap();
        let config = SimConfig {
            gain_scale: 5.0,
            ..SimConfig::default()
        };
        let steps = (seconds / (config.physics_dt as f64 * config.decimation as f64)) as usize;
        let mut batch = Batch::new(&robot, config, Randomization::none(), 1, 0, 1).unwrap();
        let home = batch.model().default_targets();
        for _ in 0..steps {
            batch.step(&home).unwrap();
        }
        let frame = batch.frames().next().unwrap();
        let actuators = batch.model().actuators.len();
        assert_eq!(got["nu"], actuators, "{name}");
        assert_eq!(
            got["nv"],
            actuators + 6,
            "{name}: a free root and one hinge per actuator"
        );
        let mass = got["mass"].as_f64().unwrap();
        assert!(
            (mass - robot.description.total_mass()).abs() < 1e-6,
            "{name}: MuJoCo's mass {mass} kg against {}",
            robot.description.total_mass()
        );
        let h = got["base_height"].as_f64().unwrap();
        let rapier_h = frame.base_pos[2] as f64;
        assert!(
            (h - rapier_h).abs() < 1e-3,
            "{name}: MuJoCo stands its root at {h:.4} m, rapier at {rapier_h:.4} m"
        );
        let q = got["q"].as_array().unwrap();
        let mut largest = 0.0f64;
        for (i, a) in batch.model().actuators.iter().enumerate() {
            let (mq, rq) = (q[i].as_f64().unwrap(), frame.q[i] as f64);
            largest = largest.max((mq - rq).abs());
            assert!(
                (mq - rq).abs() < 0.01,
                "{name}: {} at {mq:.4} rad in MuJoCo, {rq:.4} in rapier",
                a.name
            );
        }

        eprintln!(
            "{name}: root at {h:.4} m in MuJoCo, {rapier_h:.4} m in rapier; joints within {largest:.4} rad"
        );

        // The benchmark's MuJoCo side runs on it and reports a rate.
        let script =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/mujoco/bench_standing.py");
        let report: Value = serde_json::from_str(
            python(&[
                script.to_str().unwrap(),
                xml,
                "--seconds",
                "0.2",
                "--windows",
                "1",
            ])
            .trim(),
        )
        .unwrap();
        assert!(report["physics_steps_per_s"].as_f64().unwrap() > 0.0);
        assert!(
            report["base_height"].as_f64().unwrap() > 0.6,
            "{name} stands: {report}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
