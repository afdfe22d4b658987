//! `pdwlab export-policy` end to end: a trained smoke policy (an MLP with
//! the observation normaliser, and an LSTM) exported to ONNX, read back,
//! and run by ONNX Runtime — an independent runtime, the one the robot side
//! uses — through `tools/deploy/check_onnx.py` on the 1,000 observations
//! recorded beside it, the LSTM's state carried over whole episodes.
//!
//! The ONNX Runtime half needs `python3` with `onnxruntime` and `numpy`
//! (`pip install onnxruntime numpy`). Where they are missing it says so and
//! passes, unless `PDWLAB_ONNX_TESTS=1` (set by `.ci/run`, which installs
//! them) makes it fail instead.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::*;
use serde_json::Value;

fn pdwlab(args: &[&str]) -> String {
    let out = Command::new(BIN).args(args).output().expect("pdwlab runs");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    );
    assert!(out.status.success(), "pdwlab {args:?}:\n{stdout}\n{stderr}");
    stdout
}

fn check_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/deploy/check_onnx.py")
}

/// What is missing to run ONNX Runtime, if anything.
fn missing_runtime() -> Option<String> {
    let ok = Command::new("python3")
        .args(["-c", "import onnxruntime, numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    (!ok).then(|| "python3 with onnxruntime and numpy (pip install onnxruntime numpy)".into())
}

/// Trains a smoke run with `sets` into `dir` and exports it; the ONNX
/// file's metadata.
fn train_and_export(dir: &Path, sets: &[&str]) -> (PathBuf, BTreeMap<String, String>) {
    let run = dir.join("run");
    let study = forward_toml();
    let mut args = vec![
        "train",
        "--study",
        study.to_str().unwrap(),
        "--condition",
        "flat",
        "--seed",
        "5",
        "--scale",
        "smoke",
        "--out",
        run.to_str().unwrap(),
        "--threads",
        "1",
        "--quiet",
        "--set",
        "normalize_obs=true",
    ];
    for s in sets {
        args.extend(["--set", s]);
    }
    pdwlab(&args);
    let onnx = dir.join("policy.onnx");
    let out = pdwlab(&[
        "export-policy",
        "--run",
        run.to_str().unwrap(),
        "-o",
        onnx.to_str().unwrap(),
        "--record-envs",
        "5",
        "--record-steps",
        "200",
        "--threads",
        "1",
    ]);
    assert!(out.contains("1000 observations"), "{out}");
    let model = rl::onnx::read(&std::fs::read(&onnx).unwrap()).unwrap();
    assert_eq!(model.opset_import[0].version, rl::onnx::OPSET);
    let meta = model
        .metadata_props
        .iter()
        .map(|e| (e.key.clone(), e.value.clone()))
        .collect();
    (onnx, meta)
}

fn names(v: &[rl::onnx::proto::ValueInfoProto]) -> Vec<&str> {
    v.iter().map(|i| i.name.as_str()).collect()
}

#[test]
fn an_exported_policy_carries_what_the_robot_needs_and_runs_in_onnx_runtime_as_in_pdwlab() {
    let dir = temp_dir("onnx");
    let mlp = dir.join("mlp");
    let lstm = dir.join("lstm");
    let (mlp_file, meta) = train_and_export(&mlp, &[]);
    let (lstm_file, lstm_meta) = train_and_export(
        &lstm,
        &["policy_override=lstm", "lstm_hidden=16", "lstm_head=[16]"],
    );
    // The metadata of the planar G1: six joints in the policy's order, the
    // gains and pose of the robot description, the task's action scale and
    // control period, the observation layout and the provenance.
    let joints: Vec<&str> = meta["joint_names"].split(',').collect();
    assert_eq!(joints.len(), 6, "{meta:?}");
    assert_eq!(joints[0], "left_hip_pitch_joint");
    for key in ["default_joint_pos", "joint_stiffness", "joint_damping"] {
        assert_eq!(meta[key].split(',').count(), 6, "{key}: {meta:?}");
        assert!(meta[key].split(',').all(|v| v.parse::<f64>().is_ok()));
    }
    assert_eq!(meta["action_scale"], "0.25");
    assert_eq!(meta["control_period_s"], "0.02");
    assert_eq!(meta["observation_sizes"], "3,3,3,6,6,6");
    assert_eq!(meta["observation_history"], "5");
    assert_eq!(
        (
            meta["study"].as_str(),
            meta["condition"].as_str(),
            meta["seed"].as_str()
        ),
        ("forward", "flat", "5")
    );
    assert_eq!(meta["checkpoint_update"], "3");
    assert!(!meta.contains_key("recurrent_state"));
    assert!(lstm_meta.contains_key("recurrent_state"));
    let (m, l) = (
        rl::onnx::read(&std::fs::read(&mlp_file).unwrap()).unwrap(),
        rl::onnx::read(&std::fs::read(&lstm_file).unwrap()).unwrap(),
    );
    let (mg, lg) = (m.graph.unwrap(), l.graph.unwrap());
    assert_eq!(names(&mg.input), ["obs"]);
    assert_eq!(names(&mg.output), ["actions"]);
    assert_eq!(names(&lg.input), ["obs", "h_in", "c_in"]);
    assert_eq!(names(&lg.output), ["actions", "h_out", "c_out"]);
    assert!(lg.node.iter().any(|n| n.op_type == "LSTM"));
    assert!(
        mg.node.iter().any(|n| n.op_type == "Sub"),
        "normaliser in the graph"
    );

    if let Some(what) = missing_runtime() {
        assert!(
            std::env::var("PDWLAB_ONNX_TESTS").as_deref() != Ok("1"),
            "PDWLAB_ONNX_TESTS=1 but {what} is missing"
        );
        eprintln!("skipped the ONNX Runtime half: {what} is missing");
        let _ = std::fs::remove_dir_all(&dir);
        return;
    }
    // And the walking laptop policy of the fixture (a trained normaliser).
    let walker = dir.join("walker.onnx");
    pdwlab(&[
        "export-policy",
        "--run",
        concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/flat-walker"),
        "-o",
        walker.to_str().unwrap(),
        "--threads",
        "1",
    ]);
    for file in [&mlp_file, &lstm_file, &walker] {
        let out = Command::new("python3")
            .arg(check_script())
            .arg(file)
            .arg("--json")
            .output()
            .expect("python3 runs");
        let stdout = String::from_utf8_lossy(&out.stdout);
        let report: Value = serde_json::from_str(stdout.trim())
            .unwrap_or_else(|e| panic!("{e}: {stdout}\n{}", String::from_utf8_lossy(&out.stderr)));
        assert!(out.status.success(), "{report}");
        assert_eq!(report["observations"], 1000);
        let diff = report["max_abs_difference"].as_f64().unwrap();
        assert!(diff <= 1e-5, "{}: {diff}", file.display());
        assert_eq!(
            report["metadata"]["joint_names"],
            meta["joint_names"].as_str()
        );
    }
    // The check can fail: a perturbed recording is caught.
    let parity = lstm_file.with_extension("parity.json");
    let mut rec: Value = serde_json::from_str(&std::fs::read_to_string(&parity).unwrap()).unwrap();
    rec["actions"][7] = Value::from(rec["actions"][7].as_f64().unwrap() + 1e-3);
    let bad = lstm.join("perturbed.json");
    std::fs::write(&bad, rec.to_string()).unwrap();
    let out = Command::new("python3")
        .arg(check_script())
        .arg(&lstm_file)
        .arg("--recording")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(
        !out.status.success(),
        "a difference of 1e-3 must fail the check"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
