//! rerun recordings of evaluation episodes (issue 23), end to end through
//! the binary. Built with `--features rerun`: `pdwlab eval --record` writes
//! an `.rrd` that rerun's own decoder reads back with the expected entity
//! paths and one time point per recorded control step, and a worker under
//! `rerun_recording=true` stores one per evaluation protocol. Built
//! without it (the default, and CI's test run): both say clearly that the
//! feature is missing, the worker before it trains.

mod common;

use std::path::Path;
use std::process::Command;

use common::*;

fn pdwlab(args: &[&str]) -> (bool, String, String) {
    pdwlab_logged(args, "info")
}

/// A smoke run of the forward study's `flat` condition, trained into `dir`.
fn train_smoke(dir: &Path) {
    let (ok, out, err) = pdwlab(&[
        "train",
        "--study",
        forward_toml().to_str().unwrap(),
        "--condition",
        "flat",
        "--seed",
        "1",
        "--scale",
        "smoke",
        "--out",
        dir.to_str().unwrap(),
        "--threads",
        "1",
    ]);
    assert!(ok, "{out}\n{err}");
}

/// `pdwlab up` on `data`, one worker, the `flat` condition of the forward
/// study at smoke scale with `rerun_recording=true`: (succeeded, stdout, stderr).
fn up_recording(data: &Path) -> (bool, String, String) {
    let out = Command::new(BIN)
        .args(["up", "--data", data.to_str().unwrap(), "--workers", "1"])
        .args(["--bind", "127.0.0.1:0", "--threads", "1"])
        .args([
            "--submit",
            forward_toml().to_str().unwrap(),
            "--scale",
            "smoke",
        ])
        .args(["--conditions", "flat", "--seeds", "1"])
        .args(["--set", "rerun_recording=true", "--exit-when-done"])
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

#[cfg(feature = "rerun")]
mod with_rerun {
    use super::*;
    use re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    use std::collections::BTreeSet;

    /// (entity paths, distinct `sim_time` points, stores) of an `.rrd`
    /// file, read with rerun's decoder.
    fn read_back(bytes: &[u8]) -> (BTreeSet<String>, usize, usize) {
        let mut entities = BTreeSet::new();
        let mut times = BTreeSet::new();
        let mut stores = BTreeSet::new();
        for msg in DecoderApp::decode_lazy(bytes) {
            match msg.expect("a well-formed stream") {
                LogMsg::SetStoreInfo(info) => {
                    stores.insert(format!("{:?}", info.info.store_id));
                }
                LogMsg::ArrowMsg(_, arrow) => {
                    let chunk = Chunk::from_arrow_msg(&arrow).expect("a chunk");
                    entities.insert(chunk.entity_path().to_string());
                    for (name, column) in chunk.timelines() {
                        assert_eq!(name.as_str(), "sim_time", "the only timeline");
                        times.extend(column.times_raw().iter().copied());
                    }
                }
                LogMsg::BlueprintActivationCommand(_) => {}
            }
        }
        (entities, times.len(), stores.len())
    }

    #[test]
    fn eval_record_writes_an_rrd_that_rerun_reads_back() {
        let d = temp_dir("record");
        let run = d.join("run");
        train_smoke(&run);
        let rrd = d.join("episode.rrd");
        let gait = d.join("episode.json");
        let (ok, out, err) = pdwlab(&[
            "eval",
            "--run",
            run.to_str().unwrap(),
            "--episodes",
            "2",
            "--threads",
            "1",
            "--record",
            rrd.to_str().unwrap(),
            "--gait",
            gait.to_str().unwrap(),
        ]);
        assert!(ok, "{out}\n{err}");
        let bytes = std::fs::read(&rrd).unwrap();
        assert!(bytes.starts_with(protocol::RRD_MAGIC));
        let trace: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&gait).unwrap()).unwrap();
        let frames = trace["frames"].as_array().unwrap().len();
        assert!(
            frames > 10,
            "the smoke policy stands a while: {frames} frames"
        );
        let (entities, time_points, stores) = read_back(&bytes);
        assert_eq!(stores, 1, "one recording");
        // One time point per control step the episode lasted: the same
        // steps as the stride viewer's trace.
        assert_eq!(time_points, frames);
        let joints: Vec<&str> = trace["joints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|j| j.as_str().unwrap())
            .collect();
        // The feet are bodies; a body's first point in the trace is its own.
        let points = trace["points"].as_array().unwrap();
        let feet: Vec<&str> = trace["feet"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| points[i.as_u64().unwrap() as usize].as_str().unwrap())
            .collect();
        assert_eq!(feet.len(), 2);
        let mut want: Vec<String> = vec![
            "/world".into(),
            "/world/floor".into(),
            "/world/gravity".into(),
            "/world/robot/pelvis".into(),
            "/velocity/command/v_x".into(),
            "/velocity/realised/v_x".into(),
            "/velocity/realised/yaw_rate".into(),
            "/reward/total".into(),
            "/reward/terms/lin_vel_tracking".into(),
        ];
        want.extend(joints.iter().map(|j| format!("/power/{j}")));
        for f in &feet {
            want.push(format!("/world/contact_force/{f}"));
            want.push(format!("/contact/{f}"));
        }
        for w in &want {
            assert!(entities.contains(w), "{w} missing from {entities:?}");
        }
        // Every body carries its collision primitives as static children.
        assert!(
            entities
                .iter()
                .any(|e| e.starts_with(&format!("/world/robot/{}/", feet[0]))),
            "{entities:?}"
        );
        assert!(
            err.contains("open it with `rerun"),
            "the command says how to open it: {err}"
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_worker_under_rerun_recording_stores_one_recording_per_protocol() {
        let data = temp_dir("worker-record");
        let (ok, out, err) = up_recording(&data);
        assert!(ok, "{out}\n{err}");
        let dir = data.join("artifacts").join("run-1");
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with("recording-"))
            .collect();
        names.sort();
        // The smoke scale's plan: fixed speeds 0.5 and 1.0, the forward
        // phase, pushes at 1.0 m/s.
        assert_eq!(
            names,
            [
                "recording-fixed_speed-0.5.rrd",
                "recording-fixed_speed-1.rrd",
                "recording-forward_phase-0.rrd",
                "recording-push_recovery-1.rrd",
            ],
            "{out}"
        );
        for n in &names {
            let (entities, _, _) = read_back(&std::fs::read(dir.join(n)).unwrap());
            // The scene is there even for an episode that fell at once.
            assert!(entities.contains("/world/floor"), "{n}");
            assert!(
                entities
                    .iter()
                    .any(|e| e.starts_with("/world/robot/pelvis/")),
                "{n}: {entities:?}"
            );
        }
        let _ = std::fs::remove_dir_all(&data);
    }
}

#[cfg(not(feature = "rerun"))]
mod without_rerun {
    use super::*;

    #[test]
    fn eval_record_says_the_build_has_no_rerun() {
        let d = temp_dir("no-record");
        let run = d.join("run");
        train_smoke(&run);
        let rrd = d.join("episode.rrd");
        let (ok, out, err) = pdwlab(&[
            "eval",
            "--run",
            run.to_str().unwrap(),
            "--episodes",
            "1",
            "--record",
            rrd.to_str().unwrap(),
        ]);
        assert!(!ok, "{out}");
        assert!(
            err.contains("--record") && err.contains("--features rerun"),
            "{err}"
        );
        assert!(!rrd.exists(), "nothing written");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_worker_without_rerun_fails_a_recording_run_before_training() {
        let data = temp_dir("no-worker-record");
        let (ok, out, err) = up_recording(&data);
        assert!(!ok, "the study fails: {out}");
        // The run's reason names the key and the remedy, and nothing was
        // trained: no checkpoint was stored.
        let text = format!("{out}\n{err}");
        assert!(
            text.contains("rerun_recording") && text.contains("--features rerun"),
            "{text}"
        );
        assert!(
            !data.join("artifacts").join("run-1").exists()
                || std::fs::read_dir(data.join("artifacts").join("run-1"))
                    .unwrap()
                    .next()
                    .is_none(),
            "no checkpoint was stored"
        );
        let _ = std::fs::remove_dir_all(&data);
    }
}
