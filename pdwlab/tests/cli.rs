//! The command line as a user runs it: the real binary, real files.

use std::process::Command;

fn pdwlab(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pdwlab"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("the pdwlab binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn robot_show_prints_mass_and_locked_joints() {
    let (ok, out, err) = pdwlab(&["robot", "show", "g1_29dof"]);
    assert!(ok, "{err}");
    assert!(out.contains("total mass 33.3411 kg"), "{out}");
    assert!(out.contains("joints (29 actuated of 29)"), "{out}");
    let (ok, out, err) = pdwlab(&["robot", "show", "g1_sagittal"]);
    assert!(ok, "{err}");
    assert!(
        out.contains("joints (6 actuated of 29)") && out.contains("locked at"),
        "{out}"
    );
    let (ok, _, err) = pdwlab(&["robot", "show", "g1_99dof"]);
    assert!(!ok && err.contains("unknown robot `g1_99dof`"), "{err}");
}

#[test]
fn robot_import_writes_a_loadable_description() {
    let dir = std::env::temp_dir().join(format!("pdwlab-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let urdf = dir.join("arm.urdf");
    std::fs::write(
        &urdf,
        r#"<robot name="arm">
          <link name="base"><inertial><mass value="2"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>
            <collision><geometry><mesh filename="base.stl"/></geometry></collision></link>
          <link name="arm"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
            <collision><geometry><sphere radius="0.05"/></geometry></collision></link>
          <joint name="shoulder" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 1 0"/>
            <limit lower="-1" upper="1" effort="5" velocity="2"/></joint>
        </robot>"#,
    )
    .unwrap();
    let toml = dir.join("arm.toml");
    let (ok, _, err) = pdwlab(&[
        "robot",
        "import",
        urdf.to_str().unwrap(),
        "-o",
        toml.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(
        err.contains("skipped collision on base: mesh base.stl"),
        "{err}"
    );
    let (ok, out, err) = pdwlab(&["robot", "show", toml.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert!(
        out.contains("total mass 3.0000 kg") && out.contains("shoulder"),
        "{out}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_sim_prints_one_json_object_and_rejects_bad_input() {
    let (ok, out, err) = pdwlab(&[
        "bench",
        "sim",
        "--robot",
        "g1_sagittal",
        "--envs",
        "2",
        "--threads",
        "1",
        "--control-steps",
        "5",
        "--json",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
    for key in [
        "robot",
        "envs",
        "threads",
        "physics_steps_per_s",
        "physics_steps_per_s_per_thread",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {out}");
    }
    assert_eq!(v["robot"], "g1_sagittal");
    let (ok, _, err) = pdwlab(&["bench", "sim", "--threads", "0", "--control-steps", "1"]);
    assert!(!ok && err.contains("threads"), "{err}");
    let (ok, _, err) = pdwlab(&["bench", "learn", "cartpole", "--steps", "10"]);
    assert!(!ok && err.contains("pendulum"), "{err}");
}

#[test]
fn architecture_map_names_only_paths_that_exist() {
    // Every `crate/` heading and every `file.rs` listed under it in
    // ARCHITECTURE.md must exist, so the map cannot drift from the code.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let text = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
    let mut krate: Option<String> = None;
    let mut checked = 0;
    for line in text.lines() {
        if let Some(h) = line.strip_prefix("### `") {
            let dir = h.trim_end_matches('`').trim_end_matches('/');
            assert!(
                root.join(dir).is_dir(),
                "ARCHITECTURE.md names missing crate `{dir}/`"
            );
            krate = Some(dir.to_owned());
            checked += 1;
        } else if let (Some(k), Some(rest)) = (&krate, line.strip_prefix("- `")) {
            for name in rest.split('`').step_by(2).flat_map(|s| s.split(", ")) {
                if name.ends_with(".rs") {
                    assert!(
                        root.join(k).join("src").join(name).is_file(),
                        "ARCHITECTURE.md names missing {k}/src/{name}"
                    );
                    checked += 1;
                }
            }
        }
    }
    assert!(
        checked >= 10,
        "only {checked} paths found: has the map's format changed?"
    );
}
