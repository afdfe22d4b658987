//! The command line as a user runs it: the real binary, real files.

mod common;

use std::process::Command;

fn pdwlab(args: &[&str]) -> (bool, String, String) {
    common::pdwlab_logged(args, "warn")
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
fn output_cut_short_by_its_reader_is_not_an_error() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    // `pdwlab clips synth --seconds 600 | head -1`: 18,000 rows, far more
    // than a pipe buffers, so the writer meets the closed pipe.
    let mut child = Command::new(env!("CARGO_BIN_EXE_pdwlab"))
        .args(["clips", "synth", "--seconds", "600"])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the pdwlab binary runs");
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.starts_with("x,y,z,"), "{first}");
    // The reader is dropped here: the pipe is closed.
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}: {err}", out.status);
    assert!(!err.contains("Broken pipe"), "{err}");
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
fn architecture_map_and_source_tree_agree_in_both_directions() {
    // Every `crate/` heading of ARCHITECTURE.md must exist, every `file.rs`
    // named in its section must be in that crate's `src/`, and every file of
    // a mapped crate's `src/` but its root must be named in its section: the map cannot
    // drift from the code either way.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let text = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
    let mut sections: Vec<(String, String)> = Vec::new();
    for line in text.lines() {
        if let Some(h) = line.strip_prefix("### `") {
            let dir = h.trim_end_matches('`').trim_end_matches('/').to_owned();
            assert!(
                root.join(&dir).is_dir(),
                "ARCHITECTURE.md names missing crate `{dir}/`"
            );
            sections.push((dir, String::new()));
        } else if line.starts_with("## ") {
            sections.push((String::new(), String::new()));
        } else if let Some((_, body)) = sections.last_mut() {
            body.push_str(line);
            body.push('\n');
        }
    }
    let mut checked = 0;
    // The vendored rapier is a patched dependency, mapped as a whole.
    for (dir, body) in sections
        .iter()
        .filter(|(d, _)| !d.is_empty() && !d.starts_with("vendor/"))
    {
        let src = root.join(dir).join("src");
        // Files are named by their path under `src/` (`api/mod.rs`); a
        // path outside it (`server/tests/leases.rs`) must exist too.
        let named: std::collections::BTreeSet<&str> = body
            .split('`')
            .skip(1)
            .step_by(2)
            .flat_map(|s| s.split(", "))
            .filter(|n| n.ends_with(".rs") && !n.contains(' '))
            .collect();
        for name in &named {
            assert!(
                src.join(name).is_file()
                    || root.join(dir).join(name).is_file()
                    || root.join(name).is_file(),
                "ARCHITECTURE.md names missing {dir}/src/{name}"
            );
            checked += 1;
        }
        if !src.is_dir() {
            continue;
        }
        let mut stack = vec![src.clone()];
        while let Some(d) = stack.pop() {
            for entry in std::fs::read_dir(&d).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    stack.push(path);
                    continue;
                }
                let file = path
                    .strip_prefix(&src)
                    .unwrap()
                    .to_str()
                    .unwrap()
                    .replace('\\', "/");
                // A crate root is its heading's subject; every other file is named.
                if file.ends_with(".rs") && file != "lib.rs" && file != "main.rs" {
                    assert!(
                        named.contains(file.as_str()),
                        "{dir}/src/{file} is not in ARCHITECTURE.md's section on `{dir}/`"
                    );
                }
            }
        }
    }
    assert!(
        checked >= 40,
        "only {checked} paths found: has the map's format changed?"
    );
}

fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("pdwlab-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn json(out: &str) -> serde_json::Value {
    serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("not one JSON object ({e}): {out}"))
}

#[test]
fn train_then_eval_at_smoke_scale() {
    let d = scratch("train");
    let run = d.join("run");
    let run_s = run.to_str().unwrap();
    let study = concat!(env!("CARGO_MANIFEST_DIR"), "/../experiments/forward.toml");
    let (ok, out, err) = pdwlab(&[
        "train",
        "--study",
        study,
        "--condition",
        "flat",
        "--seed",
        "42",
        "--scale",
        "smoke",
        "--out",
        run_s,
        "--set",
        "updates=2",
        "--threads",
        "1",
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("update      2/2"), "{out}");
    assert!(run.join("checkpoint.safetensors").is_file() && run.join("train_log.jsonl").is_file());
    let (ok, out, err) = pdwlab(&[
        "eval",
        "--run",
        run_s,
        "--episodes",
        "2",
        "--threads",
        "1",
        "--json",
    ]);
    assert!(ok, "{err}");
    let v = json(&out);
    for k in ["survival", "tracking_error", "mean_speed", "distance"] {
        assert!(v[k].is_number(), "{k} in {out}");
    }
    // The cross-engine check evaluates the same checkpoint in both engines.
    let (ok, out, err) = pdwlab(&[
        "bench",
        "engines",
        "--run",
        run_s,
        "--episodes",
        "2",
        "--json",
    ]);
    assert!(ok, "{err}");
    let v = json(&out);
    let engines: Vec<&str> = v["engines"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["engine"].as_str().unwrap())
        .collect();
    assert_eq!(engines, ["planar", "rapier"], "{out}");
    assert!(
        v["agree"].is_boolean() && v["cot_change"].is_number(),
        "{out}"
    );
    // The same episodes as hardware traversal logs, read back by the
    // distance recovery (a smoke policy falls at once: no steady segment to
    // trim, so none is).
    let logs = d.join("logs");
    let (ok, _, err) = pdwlab(&[
        "eval",
        "--run",
        run_s,
        "--episodes",
        "2",
        "--threads",
        "1",
        "--log-hardware-format",
        logs.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let files: Vec<String> = ["episode-000.csv", "episode-001.csv"]
        .iter()
        .map(|f| logs.join(f).to_str().unwrap().to_string())
        .collect();
    let mut args = vec![
        "hardware",
        "recover",
        "--robot",
        "g1_sagittal",
        "--rise-s",
        "0",
    ];
    args.extend(["--end-margin-s", "0", "--json"]);
    args.extend(files.iter().map(String::as_str));
    let (ok, out, err) = pdwlab(&args);
    assert!(ok, "{err}");
    let lines: Vec<serde_json::Value> = out.lines().map(json).collect();
    assert_eq!(lines.len(), 2, "{out}");
    for r in &lines {
        assert!(
            r["distance"].is_number() && r["true_distance"].is_number(),
            "{r}"
        );
        assert_eq!(r["logged_contact"], true, "{r}");
    }
    // An unknown override key and an unknown condition are errors that name them.
    let (ok, _, err) = pdwlab(&[
        "train",
        "--study",
        study,
        "--condition",
        "flat",
        "--seed",
        "1",
        "--scale",
        "smoke",
        "--out",
        d.join("x").to_str().unwrap(),
        "--set",
        "updatez=2",
    ]);
    assert!(
        !ok && err.contains("updatez") && err.contains("unknown key"),
        "{err}"
    );
    let (ok, _, err) = pdwlab(&[
        "train",
        "--study",
        study,
        "--condition",
        "flot",
        "--seed",
        "1",
        "--scale",
        "smoke",
        "--out",
        d.join("y").to_str().unwrap(),
    ]);
    assert!(
        !ok && err.contains("flot") && err.contains("flat-vb"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(d);
}

/// `walk-curve` evaluates every checkpoint `keep_checkpoints` kept, in
/// update order, under the run's own check (forward speeds for a forward
/// run, the omnidirectional commands for an omnidirectional one).
#[test]
fn walk_curve_evaluates_every_kept_checkpoint() {
    let d = scratch("walk-curve");
    for (study, condition, check, commands) in [
        (
            "forward.toml",
            "flat",
            "forward",
            ["0.5 m/s", "1 m/s", "1.5 m/s"].as_slice(),
        ),
        (
            "omni.toml",
            "baseline",
            "omni",
            ["forward", "backward", "lateral", "turning"].as_slice(),
        ),
    ] {
        let run = d.join(check);
        let run_s = run.to_str().unwrap();
        let study = format!("{}/../experiments/{study}", env!("CARGO_MANIFEST_DIR"));
        let (ok, _, err) = pdwlab(&[
            "train",
            "--study",
            &study,
            "--condition",
            condition,
            "--seed",
            "3",
            "--scale",
            "smoke",
            "--out",
            run_s,
            "--threads",
            "1",
            "--set",
            "updates=3",
            "--set",
            "checkpoint_every=2",
            "--set",
            "keep_checkpoints=true",
            "--quiet",
        ]);
        assert!(ok, "{err}");
        // Update 2 (checkpoint_every) and update 3 (the last).
        for u in ["u000002", "u000003"] {
            let kept = run.join("checkpoints").join(u);
            assert!(
                kept.join("checkpoint.safetensors").is_file(),
                "{}",
                kept.display()
            );
            assert!(kept.join("run.json").is_file(), "{}", kept.display());
        }
        let (ok, out, err) = pdwlab(&[
            "walk-curve",
            "--run",
            run_s,
            "--episodes",
            "2",
            "--threads",
            "1",
            "--json",
        ]);
        assert!(ok, "{err}");
        let v = json(&out);
        assert_eq!(v["check"], check, "{out}");
        let points = v["checkpoints"].as_array().unwrap();
        let updates: Vec<u64> = points
            .iter()
            .map(|p| p["update"].as_u64().unwrap())
            .collect();
        assert_eq!(updates, [2, 3], "{out}");
        for p in points {
            let names: Vec<&str> = p["commands"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| c["command"].as_str().unwrap())
                .collect();
            assert_eq!(names, commands, "{out}");
            assert!(
                p["env_steps"].as_u64().unwrap() > 0 && p["elapsed_s"].is_number(),
                "{p}"
            );
            // Three updates of four environments do not walk.
            assert_eq!(p["walks"], false, "{p}");
        }
        assert!(v["first_walking_update"].is_null(), "{out}");
        // Each command carries its CoT (null: under 0.5 m an episode), and
        // the curve says when CoT settled (null without one at the end).
        assert!(
            points
                .iter()
                .flat_map(|p| p["commands"].as_array().unwrap())
                .all(|c| c
                    .get("cot")
                    .is_some_and(|c| c.is_null() || c.as_f64() > Some(0.0))),
            "{out}"
        );
        let settled = v.get("cot_settled_update");
        assert!(
            settled.is_some_and(|s| s.is_null() || updates.contains(&s.as_u64().unwrap_or(0))),
            "{out}"
        );
    }
    // A run that kept none says how to keep them.
    let (ok, _, err) = pdwlab(&["walk-curve", "--run", d.to_str().unwrap()]);
    assert!(!ok, "a directory without a run is an error");
    let run = d.join("forward");
    std::fs::remove_dir_all(run.join("checkpoints")).unwrap();
    let (ok, _, err2) = pdwlab(&["walk-curve", "--run", run.to_str().unwrap()]);
    assert!(
        !ok && err2.contains("keep_checkpoints=true"),
        "{err}\n{err2}"
    );
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn stats_commands_print_the_specified_json() {
    let d = scratch("stats");
    let pairs = d.join("pairs.csv");
    std::fs::write(
        &pairs,
        "a,b\n0.4463,0.4161\n0.4512,0.4250\n0.4391,0.4102\n0.4580,0.4233\n0.4437,0.4095\n",
    )
    .unwrap();
    let p = pairs.to_str().unwrap();
    let (ok, out, err) = pdwlab(&["stats", "paired-t", "--csv", p, "--a", "a", "--b", "b"]);
    assert!(ok, "{err}");
    let v = json(&out);
    assert_eq!(v["n"], 5);
    assert_eq!(v["df"], 4.0);
    // scipy.stats.ttest_rel on the same data (tests/fixtures/scipy.json of the analysis crate).
    assert!(
        (v["t"].as_f64().unwrap() - 19.146048843299926).abs() < 1e-9,
        "{out}"
    );
    for k in ["mean_diff", "p", "ci_low", "ci_high"] {
        assert!(v[k].is_number(), "{k} in {out}");
    }
    let (ok, out, _) = pdwlab(&[
        "stats",
        "paired-t",
        "--csv",
        p,
        "--a",
        "a",
        "--b",
        "b",
        "--alternative",
        "less",
    ]);
    assert!(ok && json(&out)["ci_low"].is_null(), "{out}");
    let (ok, _, err) = pdwlab(&["stats", "paired-t", "--csv", p, "--a", "a", "--b", "c"]);
    assert!(!ok && err.contains("no column `c`"), "{err}");

    let (ok, out, err) = pdwlab(&[
        "stats",
        "bootstrap",
        "--csv",
        p,
        "--col",
        "a",
        "--method",
        "bca",
        "--resamples",
        "2000",
        "--confidence",
        "0.9",
        "--seed",
        "1",
    ]);
    assert!(ok, "{err}");
    let v = json(&out);
    let (e, lo, hi) = (
        v["estimate"].as_f64().unwrap(),
        v["low"].as_f64().unwrap(),
        v["high"].as_f64().unwrap(),
    );
    assert!(lo < e && e < hi, "{out}");

    let fac = d.join("fac.csv");
    std::fs::write(&fac, "seed,a,b,y\n1,0,0,1.0\n1,1,0,0.9\n1,0,1,0.8\n1,1,1,0.6\n2,0,0,2.0\n2,1,0,1.9\n2,0,1,1.7\n2,1,1,1.4\n").unwrap();
    let (ok, out, err) = pdwlab(&["stats", "factorial", "--csv", fac.to_str().unwrap()]);
    assert!(ok, "{err}");
    let v = json(&out);
    // seed 1: a −10 %, b −20 %, both −40 %, additive −30 %, interaction −10 %;
    // seed 2: a −5 %, b −15 %, both −30 %, additive −20 %, interaction −10 %.
    assert!(
        (v["effect_a"]["mean"].as_f64().unwrap() + 7.5).abs() < 1e-9,
        "{out}"
    );
    assert!(
        (v["additive"]["mean"].as_f64().unwrap() + 25.0).abs() < 1e-9,
        "{out}"
    );
    assert!(
        (v["interaction"]["mean"].as_f64().unwrap() + 10.0).abs() < 1e-9,
        "{out}"
    );
    for k in ["effect_b", "both", "interaction_t", "interaction_p_less"] {
        assert!(!v[k].is_null(), "{k} in {out}");
    }

    let sm = d.join("sm.csv");
    std::fs::write(&sm, "condition,seed,speed,value\nA,1,0.85,1\nA,1,1.1,3\nB,1,0.9,2\nB,1,1.15,2\nA,2,0.9,2\nA,2,1.1,2\nB,2,0.95,4\nB,2,1.05,4\n").unwrap();
    let (ok, out, err) = pdwlab(&[
        "stats",
        "speed-matched",
        "--csv",
        sm.to_str().unwrap(),
        "--bin-width",
        "0.2",
    ]);
    assert!(ok, "{err}");
    let v = json(&out);
    assert!(
        v["range"].is_array()
            && v["conditions"]["A"]["mean"].is_number()
            && v["conditions"]["B"]["sd"].is_number(),
        "{out}"
    );
    let bad = d.join("bad.csv");
    std::fs::write(&bad, "condition,seed,speed,value\nA,1,fast,1\n").unwrap();
    let (ok, _, err) = pdwlab(&["stats", "speed-matched", "--csv", bad.to_str().unwrap()]);
    assert!(
        !ok && err.contains("column `speed`") && err.contains("row 1"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn the_crate_graph_keeps_its_layers() {
    // ARCHITECTURE.md's invariants on direct dependencies, from `cargo
    // metadata`: physics stays in `sim`, HTTP and SQL stay above the
    // libraries, the server and the worker do not know each other.
    let out = std::process::Command::new(env!("CARGO"))
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let deps = |krate: &str| -> Vec<String> {
        let p = meta["packages"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == krate)
            .unwrap_or_else(|| panic!("no workspace crate {krate}"));
        p["dependencies"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|d| d["kind"].is_null()) // normal dependencies, not dev or build
            .map(|d| d["name"].as_str().unwrap().to_string())
            .collect()
    };
    let service = [
        "axum",
        "sqlx",
        "ureq",
        "tokio",
        "hyper",
        "hyper-util",
        "tower",
    ];
    for krate in ["sim", "rl", "locomotion", "analysis", "protocol"] {
        let d = deps(krate);
        for s in service {
            assert!(!d.iter().any(|x| x == s), "{krate} depends on {s}");
        }
        if krate != "sim" {
            assert!(
                !d.iter().any(|x| x == "rapier3d"),
                "{krate} depends on rapier3d"
            );
        }
    }
    for (a, b) in [
        ("server", "worker"),
        ("worker", "server"),
        ("server", "sim"),
    ] {
        assert!(!deps(a).iter().any(|x| x == b), "{a} depends on {b}");
    }
    for krate in ["sim", "analysis", "protocol"] {
        assert!(
            !deps(krate).iter().any(|x| x == "candle-core" || x == "rl"),
            "{krate} depends on the trainer"
        );
    }
    assert!(
        deps("sim").iter().any(|x| x == "rapier3d"),
        "the check reads the graph"
    );
}

#[test]
fn a_walking_policy_s_simulated_traversals_recover_their_distance() {
    // The fixture walks at 1.0 m/s (its README); the paper recovers 91–100 %
    // of the true distance on simulated logs, the issue asks ≥ 90 %.
    let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/flat-walker");
    let d = scratch("walker-logs");
    let logs = d.join("logs");
    let (ok, _, err) = pdwlab(&[
        "eval",
        "--run",
        fixture,
        "--speed",
        "1.0",
        "--episodes",
        "2",
        "--threads",
        "1",
        "--log-hardware-format",
        logs.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    for contact in [None, Some("--ignore-contact")] {
        let mut args = vec!["hardware", "recover", "--robot", "g1_sagittal", "--json"];
        args.extend(contact);
        let files: Vec<String> = (0..2)
            .map(|i| {
                logs.join(format!("episode-{i:03}.csv"))
                    .display()
                    .to_string()
            })
            .collect();
        args.extend(files.iter().map(String::as_str));
        let (ok, out, err) = pdwlab(&args);
        assert!(ok, "{err}");
        for line in out.lines() {
            let r = json(line);
            let f = r["recovered_fraction"].as_f64().unwrap();
            assert!((0.9..=1.1).contains(&f), "{contact:?}: {r}");
            assert!(r["distance"].as_f64().unwrap() > 10.0, "{r}");
            assert!(r["cot"].as_f64().is_some(), "{r}");
        }
    }
    let _ = std::fs::remove_dir_all(d);
}

/// The README's `pdwlab export` row, `pdwlab export --help` and the
/// server's list of tables name the same tables (`server::results::tables::TABLES`).
#[test]
fn every_table_is_in_the_readme_and_the_export_help() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md")).unwrap();
    let row = readme
        .lines()
        .find(|l| l.starts_with("| `pdwlab export --study"))
        .expect("the README's export row");
    let (_, help, _) = pdwlab(&["export", "--help"]);
    for t in server::results::tables::TABLES {
        assert!(
            row.contains(&format!("`{}` (", t.name)),
            "README: {}",
            t.name
        );
        assert!(help.contains(t.name), "--help: {}", t.name);
        for p in t.paper_names {
            assert!(row.contains(&format!("`{p}`")), "README: {p}");
        }
    }
    let (ok, _, err) = pdwlab(&["export", "--study", "1", "--table", "nope"]);
    assert!(
        !ok && err.contains("nope") && err.contains("appd1"),
        "{err}"
    );
}
