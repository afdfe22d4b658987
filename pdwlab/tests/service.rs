//! The experiment service as it runs: the real `pdwlab` binary as server and
//! as worker processes, real SQLite files, real training at `smoke` scale.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;
use std::time::Duration;

use common::*;
use serde_json::{Value, json};

/// A curve row as the worker sends it (`UpdateLog`), at update `u`.
fn update_row(u: u64) -> Value {
    serde_json::to_value(locomotion::run::UpdateLog {
        update: u,
        ..Default::default()
    })
    .unwrap()
}

/// An episode record whose `distance` is not a number.
fn mistyped_record() -> Value {
    let mut r = episode_record();
    r["distance"] = json!("far");
    r
}

/// An episode record as the worker sends it, every field at its default.
fn episode_record() -> Value {
    serde_json::to_value(locomotion::metrics::EpisodeRecord::default()).unwrap()
}

/// `pdwlab up` on `data` with two workers, submitting `study` at smoke scale
/// with `extra` arguments, until every run has ended; asserts it succeeded
/// and returns its standard output.
fn up_smoke(data: &std::path::Path, study: &std::path::Path, extra: &[&str]) -> String {
    let out = Command::new(BIN)
        .args(["up", "--data", data.to_str().unwrap(), "--workers", "2"])
        .args(["--bind", "127.0.0.1:0", "--threads", "1"])
        .args(["--submit", study.to_str().unwrap(), "--scale", "smoke"])
        .args(extra)
        .arg("--exit-when-done")
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

#[test]
fn up_runs_a_smoke_study_end_to_end_and_exports_its_tables() {
    let data = temp_dir("e2e");
    let stdout = up_smoke(
        &data,
        &forward_toml(),
        &["--conditions", "flat,slope-vb-pw", "--seeds", "1,2"],
    );
    assert!(
        stdout.contains("4 of 4 runs succeeded, 0 failed"),
        "{stdout}"
    );
    assert!(stdout.contains("pdwlab export --server"), "{stdout}");
    // Smoke policies do not walk, and `up` says so.
    assert!(
        stdout.contains("runs that walk like the paper's policies")
            && stdout
                .contains("at all of them 0 of 4 (Flat (baseline) 0 of 2, Slope + VB + PW 0 of 2)")
            && stdout.contains("not walkers like the paper's"),
        "{stdout}"
    );
    // The data survive the service: serve them again and read everything back.
    let s = Server::start(&data, 30, "127.0.0.1:0");
    let studies = get_json(&format!("{}/api/studies", s.url));
    let study = studies[0]["id"].as_i64().unwrap();
    let rs = runs(&s, study);
    assert_eq!(rs.len(), 4);
    let mut pairs = BTreeSet::new();
    for r in &rs {
        assert_eq!(r["status"], "succeeded", "{r}");
        assert_eq!(r["scale"], "smoke");
        pairs.insert((
            r["condition"].as_str().unwrap().to_string(),
            r["seed"].as_u64().unwrap(),
        ));
        let id = r["id"].as_i64().unwrap();
        assert_curve_complete(&s, id, 3);
        let eps = get_json(&format!("{}/api/runs/{id}/episodes", s.url));
        // 4 episodes at each of 0.5 and 1.0 m/s, 4 of the phase protocol, 4
        // of push recovery (the smoke scale's evaluation of a forward study)
        // and 4 of the convergence check: the checkpoint of update 2 of 3 at
        // 1.0 m/s.
        let eps = eps.as_array().unwrap();
        assert_eq!(eps.len(), 20, "{eps:?}");
        let earlier: Vec<&Value> = eps
            .iter()
            .filter(|e| e["protocol"] == "convergence")
            .collect();
        assert_eq!(earlier.len(), 4);
        for e in earlier {
            assert_eq!(
                (&e["speed"], &e["record"]["checkpoint_update"]),
                (&json!(1.0), &json!(2)),
                "{e}"
            );
        }
        let pushed = eps
            .iter()
            .filter(|e| e["protocol"] == "push_recovery")
            .count();
        assert_eq!(pushed, 4);
        let phase: Vec<&Value> = eps
            .iter()
            .filter(|e| e["protocol"] == "forward_phase")
            .collect();
        assert_eq!(phase.len(), 4);
        for e in phase {
            // Commands drawn from U(0.4, 1.6), and each episode's sagittal work.
            let v = e["record"]["command"][0].as_f64().unwrap();
            assert!((0.4..1.6).contains(&v), "{e}");
            assert!(
                e["record"]["group_work_pos"][2].as_f64().unwrap() > 0.0,
                "{e}"
            );
        }
        assert!(eps[0]["record"]["tracking_error"].is_number(), "{}", eps[0]);
    }
    assert_eq!(pairs.len(), 4, "each condition × seed once: {pairs:?}");
    for (table, format) in [
        ("summary", "csv"),
        ("summary", "latex"),
        ("cot_vs_baseline", "csv"),
        ("appd1", "latex"),
        ("appd2", "csv"),
        // A paper name for one of ours (joint_phase).
        ("appjoint2", "latex"),
        ("speed_matched", "csv"),
        ("emergence", "csv"),
        ("emergence_vs_baseline", "latex"),
        ("convergence", "csv"),
    ] {
        let served = call(
            "get",
            &format!(
                "{}/api/studies/{study}/tables/{table}?format={format}",
                s.url
            ),
            None,
            None,
        );
        assert_eq!(served.0, 200, "{}", served.1);
        let printed = Command::new(BIN)
            .args(["export", "--server", &s.url, "--study", &study.to_string()])
            .args(["--table", table, "--format", format])
            .output()
            .unwrap();
        assert!(printed.status.success());
        assert_eq!(String::from_utf8_lossy(&printed.stdout), served.1);
    }
    // Every run's convergence check, from the checkpoint of update 2.
    let conv = get_json(&format!(
        "{}/api/studies/{study}/tables/convergence?format=json",
        s.url
    ));
    let checked: Vec<&Value> = conv["rows"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r[2] == json!(2))
        .collect();
    assert_eq!(checked.len(), 4, "{conv}");
    let csv = call(
        "get",
        &format!("{}/api/studies/{study}/tables/summary?format=csv", s.url),
        None,
        None,
    )
    .1;
    let lines: Vec<&str> = csv.lines().collect();
    // The caption (naming the episodes) as a comment, then the header.
    assert!(
        lines[0].starts_with("# ") && lines[0].contains("fixed commanded speeds"),
        "{csv}"
    );
    assert!(
        lines[1].starts_with("condition,speed,seeds,survival_mean,survival_sd"),
        "{csv}"
    );
    // Two conditions × two speeds, each over both seeds.
    assert_eq!(lines.len(), 6, "{csv}");
    assert!(lines[2].starts_with("Flat (baseline),0.500,2,"), "{csv}");
    assert_every_table_compiles(&s, study);
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn the_omni_2x2_study_trains_its_amp_conditions_and_fills_the_factorial_table() {
    // Both factors at smoke scale: the AMP conditions train against the
    // built-in kinematic walk, and every cell of Table factorial is filled.
    let data = temp_dir("omni");
    let stdout = up_smoke(&data, &omni_toml(), &["--seeds", "1,2"]);
    assert!(
        stdout.contains("8 of 8 runs succeeded, 0 failed"),
        "{stdout}"
    );
    let s = Server::start(&data, 30, "127.0.0.1:0");
    let study = get_json(&format!("{}/api/studies", s.url))[0]["id"]
        .as_i64()
        .unwrap();
    for r in runs(&s, study) {
        let curve = assert_curve_complete(&s, r["id"].as_i64().unwrap(), 3);
        // The discriminator's statistics are logged for AMP conditions only.
        let amp = r["condition"].as_str().unwrap().ends_with("-amp");
        assert_eq!(curve[0].get("amp").is_some(), amp, "{r} {}", curve[0]);
    }
    let csv = call(
        "get",
        &format!("{}/api/studies/{study}/tables/factorial?format=csv", s.url),
        None,
        None,
    )
    .1;
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 7, "{csv}");
    assert!(lines[0].contains("forward-class episodes"), "{csv}");
    for line in &lines[2..] {
        let cells: Vec<&str> = line.split(',').collect();
        assert!(
            cells[1..].iter().all(|c| c.parse::<f64>().is_ok()),
            "every factorial cell is filled: {csv}"
        );
    }
    // Every table of the 2 × 2 (factorial, sim2real, omni, …) compiles.
    assert_every_table_compiles(&s, study);
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn a_killed_worker_s_run_resumes_from_its_checkpoint_on_another_worker() {
    let data = temp_dir("crash");
    let s = Server::start(&data, 2, "127.0.0.1:0");
    let updates = 300;
    let study = submit(
        &s,
        &["flat"],
        &[5],
        &[&format!("updates={updates}"), "checkpoint_every=5"],
    );
    let run = runs(&s, study)[0]["id"].as_i64().unwrap();
    let mut reaper = Reaper(vec![s.worker(&data.join("w1"), &data.join("w1.log"))]);
    wait_until(
        "a checkpoint of the first attempt",
        Duration::from_secs(120),
        || {
            let r = get_json(&format!("{}/api/runs/{run}", s.url));
            r["checkpoint_update"].as_i64().unwrap_or(0) >= 10
        },
    );
    reaper.0[0].kill().unwrap(); // SIGKILL: no goodbye, the lease must lapse
    reaper.0[0].wait().unwrap();
    let at_kill = get_json(&format!("{}/api/runs/{run}", s.url));
    assert_eq!(at_kill["status"], "running", "{at_kill}");
    // The lease is 2 s and the sweep runs every 0.5 s; the limit is wide
    // for a loaded machine, and a failure prints what the run and the
    // killed worker said.
    wait_until_or(
        "the lapsed lease to requeue the run",
        Duration::from_secs(60),
        || get_json(&format!("{}/api/runs/{run}", s.url))["status"] == "queued",
        || {
            format!(
                "the run: {}\nthe killed worker's log:\n{}",
                get_json(&format!("{}/api/runs/{run}", s.url)),
                log_tail(&data.join("w1.log"), 30)
            )
        },
    );
    // The resume point is the checkpoint the server holds once the lease
    // has lapsed: the killed worker's training process learns of its
    // worker's end from its stdin and may upload one more checkpoint
    // before it exits (it still holds the lease); after the lapse nothing
    // more is accepted.
    let requeued = get_json(&format!("{}/api/runs/{run}", s.url));
    let checkpoint = requeued["checkpoint_update"].as_i64().unwrap();
    assert!((checkpoint as u64) < updates, "{requeued}");
    assert!(
        checkpoint >= at_kill["checkpoint_update"].as_i64().unwrap(),
        "{requeued}"
    );
    reaper
        .0
        .push(s.worker(&data.join("w2"), &data.join("w2.log")));
    wait_until("the resumed run to end", Duration::from_secs(240), || {
        all_ended(&s, study)
    });
    let r = get_json(&format!("{}/api/runs/{run}", s.url));
    assert_eq!(r["status"], "succeeded", "{r}");
    assert_eq!(r["attempts"], 2, "{r}");
    // The second worker started from the server's checkpoint, not from zero.
    let log2 = std::fs::read_to_string(data.join("w2.log")).unwrap();
    assert!(
        log2.contains(&format!("run {run} claimed (attempt 2, checkpoint Some(")),
        "{log2}"
    );
    let curve = assert_curve_complete(&s, run, updates);
    // Its clock restarts after the checkpoint it resumed from.
    let resumed_at = curve
        .windows(2)
        .position(|w| w[1]["elapsed_s"].as_f64() < w[0]["elapsed_s"].as_f64())
        .map(|i| curve[i]["update"].as_i64().unwrap())
        .expect("the elapsed time restarts where the second worker resumed");
    assert_eq!(
        resumed_at, checkpoint,
        "resumed after update {resumed_at}, not its checkpoint"
    );
    let eps = get_json(&format!("{}/api/runs/{run}/episodes", s.url));
    // 8 fixed-speed, 4 phase-protocol and 4 push-recovery episodes, each
    // once; and 4 of the convergence check where the second worker trained
    // through its checkpoint (update 240 of 300). Resumed from a later one,
    // it has none of its own and says so.
    let convergence_update = updates * 4 / 5;
    let checked = (checkpoint as u64) < convergence_update;
    let eps = eps.as_array().unwrap();
    assert_eq!(
        eps.len(),
        if checked { 20 } else { 16 },
        "no episode stored twice (resumed from update {checkpoint})"
    );
    assert!(
        eps.iter()
            .filter(|e| e["protocol"] == "convergence")
            .all(|e| e["record"]["checkpoint_update"] == convergence_update)
    );
    if !checked {
        assert!(log2.contains("no convergence check"), "{log2}");
    }
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn a_server_restart_mid_study_loses_nothing_and_the_study_completes() {
    let data = temp_dir("restart");
    let mut s = Server::start(&data, 5, "127.0.0.1:0");
    let study = submit(
        &s,
        &["flat", "flat-vb"],
        &[3],
        &["updates=600", "checkpoint_every=10"],
    );
    let _w = Reaper(vec![s.worker(&data.join("w"), &data.join("w.log"))]);
    wait_until("training progress", Duration::from_secs(120), || {
        runs(&s, study)
            .iter()
            .any(|r| r["updates_done"].as_i64().unwrap_or(0) >= 20)
    });
    assert!(!all_ended(&s, study), "the study ended before the restart");
    let addr = s.addr();
    let _ = s.child.kill();
    let _ = s.child.wait();
    std::thread::sleep(Duration::from_secs(2)); // the worker's calls fail meanwhile
    let restarted = Server::start(&data, 5, &addr);
    s = restarted;
    wait_until("the study to end", Duration::from_secs(300), || {
        all_ended(&s, study)
    });
    // The worker rode out the outage by retrying.
    let log = std::fs::read_to_string(data.join("w.log")).unwrap();
    assert!(log.contains("retrying in"), "{log}");
    for r in runs(&s, study) {
        assert_eq!(r["status"], "succeeded", "{r}");
        assert_curve_complete(&s, r["id"].as_i64().unwrap(), 600);
        let eps = get_json(&format!("{}/api/runs/{}/episodes", s.url, r["id"]));
        // The evaluation's 16 and the convergence check's 4.
        assert_eq!(eps.as_array().unwrap().len(), 20);
    }
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn eight_racing_claimers_get_each_of_twenty_runs_once() {
    let data = temp_dir("race");
    let s = Server::start(&data, 60, "127.0.0.1:0");
    let study = submit(
        &s,
        &["flat", "flat-vb", "slope-vb", "slope-vb-pw"],
        &[1, 2, 3, 4, 5],
        &[],
    );
    assert_eq!(runs(&s, study).len(), 20);
    let token = s.token("worker");
    let claimed: Vec<i64> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..8)
            .map(|w| {
                let (url, token) = (s.url.clone(), token.clone());
                scope.spawn(move || {
                    let mut mine = Vec::new();
                    loop {
                        let body = json!({ "worker": format!("racer-{w}") }).to_string();
                        let (status, text) = call(
                            "post",
                            &format!("{url}/api/worker/claim"),
                            Some(&token),
                            Some(body.as_bytes()),
                        );
                        match status {
                            200 => mine.push(
                                serde_json::from_str::<Value>(&text).unwrap()["run"]
                                    .as_i64()
                                    .unwrap(),
                            ),
                            204 => return mine,
                            other => panic!("claim answered {other}: {text}"),
                        }
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap())
            .collect()
    });
    let distinct: BTreeSet<i64> = claimed.iter().copied().collect();
    assert_eq!(claimed.len(), 20, "{claimed:?}");
    assert_eq!(distinct.len(), 20, "a run was claimed twice: {claimed:?}");
    for r in runs(&s, study) {
        assert_eq!(r["status"], "running");
        assert_eq!(r["attempts"], 1, "{r}");
    }
    let _ = std::fs::remove_dir_all(&data);
}

/// Every operation of the OpenAPI document (method, path, security).
fn operations() -> Vec<(String, String, Value)> {
    let doc = server::openapi::document();
    let mut out = Vec::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            out.push((method.clone(), path.clone(), op["security"].clone()));
        }
    }
    out
}

/// Every write route (those the document says need a token), filled in
/// with a real study and run.
fn write_routes(s: &Server, run: i64, study: i64) -> Vec<(String, String, Vec<u8>)> {
    operations()
        .into_iter()
        .filter(|(_, _, security)| {
            security.as_array().unwrap().iter().all(|s| s.as_object().is_some_and(|o| !o.is_empty()))
        })
        .map(|(method, path, _)| {
            let id = if path.starts_with("/api/studies/") { study } else { run };
            let url = path.replace("{id}", &id.to_string());
            let body = if path == "/api/studies" {
                json!({ "definition": std::fs::read_to_string(forward_toml()).unwrap(), "scale": "smoke" })
                    .to_string()
            } else {
                json!({ "worker": "w", "lease": "x", "rows": [], "reason": "r" }).to_string()
            };
            (method, format!("{}{url}", s.url), body.into_bytes())
        })
        .collect()
}

#[test]
fn every_write_route_refuses_a_missing_or_wrong_token_and_changes_nothing() {
    let data = temp_dir("auth");
    let s = Server::start(&data, 60, "127.0.0.1:0");
    let study = submit(&s, &["flat"], &[1], &[]);
    let run = runs(&s, study)[0]["id"].as_i64().unwrap();
    let before = (get_json(&format!("{}/api/studies", s.url)), runs(&s, study));
    let (submit_t, worker_t) = (s.token("submit"), s.token("worker"));
    let routes = write_routes(&s, run, study);
    assert!(routes.len() >= 10, "{}", routes.len());
    for (method, url, body) in &routes {
        // The right token of the other role is as wrong as a made-up one.
        let other = if url.contains("/api/worker/") {
            &submit_t
        } else {
            &worker_t
        };
        for token in [None, Some("not-a-token"), Some(other.as_str())] {
            let (status, text) = call(method, url, token, Some(body));
            assert_eq!(status, 401, "{method} {url} with {token:?}: {text}");
            let e: Value = serde_json::from_str(&text).unwrap();
            assert!(e["error"].as_str().unwrap().contains("token"), "{text}");
        }
    }
    let after = (get_json(&format!("{}/api/studies", s.url)), runs(&s, study));
    assert_eq!(before, after);
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn malformed_requests_get_a_4xx_naming_the_problem_and_write_nothing() {
    let data = temp_dir("bad");
    let s = Server::start(&data, 60, "127.0.0.1:0");
    let study = submit(&s, &["flat"], &[1], &[]);
    let run = runs(&s, study)[0]["id"].as_i64().unwrap();
    let toml = std::fs::read_to_string(forward_toml()).unwrap();
    let studies = format!("{}/api/studies", s.url);
    let sub = |v: Value| v.to_string().into_bytes();
    let cases: Vec<(&str, String, Vec<u8>, u16, &str)> = vec![
        ("post", studies.clone(), b"{not json".to_vec(), 422, "body"),
        ("post", studies.clone(), Vec::new(), 422, "empty"),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": toml, "scale": "smoke", "seedz": [1]})),
            422,
            "seedz",
        ),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": toml})),
            422,
            "scale",
        ),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": toml, "scale": "huge"})),
            422,
            "`huge` is not a scale",
        ),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": toml, "scale": "smoke", "conditions": ["flat", "nope"]})),
            422,
            "conditions[1]",
        ),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": toml, "scale": "smoke", "seeds": []})),
            422,
            "seeds",
        ),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": toml, "scale": "smoke", "seeds": [1, 1]})),
            422,
            "listed twice",
        ),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": toml, "scale": "smoke", "seeds": [-1]})),
            422,
            "seeds",
        ),
        (
            "post",
            studies.clone(),
            sub(
                json!({"definition": toml.replace("Flat (baseline)", "Flat\\u0000\\\\input{x}"),
                "scale": "smoke"}),
            ),
            422,
            "label: must not contain control characters",
        ),
        (
            "post",
            studies.clone(),
            sub(
                json!({"definition": toml, "scale": "smoke", "conditions": ["flat"],
                "seeds": (0..1001).collect::<Vec<u64>>()}),
            ),
            422,
            "1001 runs; one submission may create at most 1000",
        ),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": toml, "scale": "smoke", "set": ["envs=1000000000"]})),
            422,
            "envs: must be at most 16384",
        ),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": toml, "scale": "smoke", "set": ["mlp_hidden=[1000000000]"]})),
            422,
            "mlp_hidden: at most 8 layers of at most 4096 units",
        ),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": toml, "scale": "smoke", "set": ["updates=0"]})),
            422,
            "updates",
        ),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": toml, "scale": "smoke", "set": ["tilt=maybe"]})),
            422,
            "set: tilt: ",
        ),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": toml, "scale": "smoke", "max_attempts": 0})),
            422,
            "max_attempts",
        ),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": "name = \"x\"\n[condition.a]\ntilt = 3", "scale": "smoke"})),
            422,
            "definition: title: is missing",
        ),
        (
            "post",
            studies.clone(),
            sub(json!({"definition": 7, "scale": "smoke"})),
            422,
            "definition",
        ),
        (
            "post",
            format!("{}/api/runs/abc/cancel", s.url),
            Vec::new(),
            422,
            "not a positive integer",
        ),
        (
            "post",
            format!("{}/api/runs/9999/cancel", s.url),
            Vec::new(),
            404,
            "run 9999 not found",
        ),
        (
            "post",
            format!("{}/api/worker/claim", s.url),
            sub(json!({"worker": " "})),
            422,
            "worker",
        ),
        (
            "post",
            format!("{}/api/worker/runs/{run}/curve", s.url),
            sub(json!({"lease": "x", "rows": [{"update": "one"}]})),
            422,
            "rows[0].update",
        ),
        (
            "post",
            format!("{}/api/worker/runs/{run}/curve", s.url),
            sub(json!({"lease": "x", "rows": [{"update": 1, "mean_reward": "high"}]})),
            422,
            "rows[0]: mean_reward",
        ),
        (
            "post",
            format!("{}/api/worker/runs/{run}/episodes", s.url),
            sub(
                json!({"lease": "x", "rows": [{"protocol": "fixed_speed", "speed": 1.0,
                "episode": 0, "record": {"terminated": false}}]}),
            ),
            422,
            "rows[0].record: missing field `env`",
        ),
        (
            "post",
            format!("{}/api/worker/runs/{run}/episodes", s.url),
            sub(
                json!({"lease": "x", "rows": [{"protocol": "fixed_speed", "speed": 1.0,
                "episode": 0, "record": mistyped_record()}]}),
            ),
            422,
            "rows[0].record: distance: invalid type",
        ),
        (
            "post",
            format!("{}/api/worker/runs/{run}/heartbeat", s.url),
            sub(json!({"lease": "stale"})),
            409,
            "this lease was never issued for it",
        ),
        (
            "put",
            format!("{}/api/worker/runs/{run}/gait", s.url),
            b"{}".to_vec(),
            422,
            "x-pdwlab-lease: missing",
        ),
        (
            "get",
            format!("{}/api/runs/{run}/gait", s.url),
            Vec::new(),
            422,
            "protocol: missing",
        ),
        (
            "get",
            format!(
                "{}/api/runs/{run}/gait?protocol=fixed_speed&speed=fast",
                s.url
            ),
            Vec::new(),
            422,
            "speed: `fast` is not a number",
        ),
        (
            "get",
            format!("{}/api/runs/{run}/gait?protocol=fixed_speed&speed=1", s.url),
            Vec::new(),
            404,
            "gait trace of run",
        ),
        (
            "put",
            format!(
                "{}/api/worker/runs/{run}/recording?protocol=fixed_speed&speed=1",
                s.url
            ),
            b"RRF2".to_vec(),
            422,
            "x-pdwlab-lease: missing",
        ),
        (
            "get",
            format!("{}/api/runs/{run}/recording?speed=1", s.url),
            Vec::new(),
            422,
            "protocol: missing",
        ),
        (
            "get",
            format!(
                "{}/api/runs/{run}/recording?protocol=fixed_speed&speed=1",
                s.url
            ),
            Vec::new(),
            404,
            "rerun recording of run",
        ),
        (
            "get",
            format!("{}/api/runs?status=done", s.url),
            Vec::new(),
            422,
            "status",
        ),
        (
            "get",
            format!("{}/api/studies/{study}/tables/summary?format=docx", s.url),
            Vec::new(),
            422,
            "format",
        ),
        (
            "get",
            format!("{}/api/studies/{study}/tables/nope", s.url),
            Vec::new(),
            404,
            "table nope",
        ),
        (
            "get",
            format!("{}/api/no/such/route", s.url),
            Vec::new(),
            404,
            "route",
        ),
    ];
    let before = (get_json(&format!("{}/api/studies", s.url)), runs(&s, study));
    for (method, url, body, want, needle) in &cases {
        let token = if url.contains("/api/worker/") {
            Some(s.token("worker"))
        } else {
            Some(s.token("submit"))
        };
        let (status, text) = call(method, url, token.as_deref(), Some(body));
        assert_eq!(status, *want, "{method} {url}: {text}");
        let e: Value =
            serde_json::from_str(&text).unwrap_or_else(|_| panic!("{url}: not JSON: {text}"));
        let msg = e["error"].as_str().unwrap();
        assert!(
            msg.contains(needle),
            "{method} {url}: `{msg}` lacks `{needle}`"
        );
        // The field is named once (`definition: title: is missing`, not
        // `definition: definition: …`).
        if let Some(field) = e["field"].as_str() {
            let first = field.split(": ").next().unwrap_or(field);
            assert!(
                !msg.starts_with(&format!("{first}: {first}")),
                "{method} {url}: `{msg}` names its field twice"
            );
        }
    }
    let after = (get_json(&format!("{}/api/studies", s.url)), runs(&s, study));
    assert_eq!(before, after, "a refused request wrote something");
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn the_openapi_description_matches_the_routes() {
    let data = temp_dir("openapi");
    let s = Server::start(&data, 60, "127.0.0.1:0");
    let doc = get_json(&format!("{}/api/openapi.json", s.url));
    let paths = doc["paths"].as_object().unwrap();
    let mut listed = BTreeMap::new();
    for (path, ops) in paths {
        for method in ops.as_object().unwrap().keys() {
            listed.insert((method.clone(), path.clone()), ());
        }
    }
    // The document is the router's own (both come from the handlers'
    // annotations); the served one is the same.
    assert_eq!(listed.len(), operations().len());
    assert_eq!(&doc, server::openapi::document());
    for (method, path) in listed.keys() {
        let url = format!(
            "{}{}",
            s.url,
            path.replace("{id}", "1").replace("{name}", "summary")
        );
        let (status, text) = call(method, &url, None, Some(b"{}"));
        // Every described route exists: it may refuse (no token, no such
        // study), but never as an unknown route or a wrong method.
        assert_ne!(status, 405, "{method} {path}: {text}");
        assert!(
            !text.contains("\"error\":\"route "),
            "{method} {path} is not routed: {text}"
        );
    }
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn sigterm_checkpoints_and_releases_the_run_and_the_worker_exits_zero() {
    let data = temp_dir("sigterm");
    let s = Server::start(&data, 30, "127.0.0.1:0");
    let study = submit(&s, &["flat"], &[9], &["updates=400", "checkpoint_every=50"]);
    let run = runs(&s, study)[0]["id"].as_i64().unwrap();
    let mut w = Reaper(vec![s.worker(&data.join("w"), &data.join("w.log"))]);
    wait_until("training progress", Duration::from_secs(120), || {
        get_json(&format!("{}/api/runs/{run}", s.url))["updates_done"]
            .as_i64()
            .unwrap_or(0)
            >= 3
    });
    // SAFETY: kill(2) with our child's pid.
    unsafe {
        libc::kill(w.0[0].id() as i32, libc::SIGTERM);
    }
    let status = w.0[0].wait().unwrap();
    assert!(
        status.success(),
        "the worker exits 0 on SIGTERM: {status:?}"
    );
    let r = get_json(&format!("{}/api/runs/{run}", s.url));
    assert_eq!(r["status"], "queued", "released: {r}");
    assert_eq!(
        r["attempts"], 0,
        "a release does not spend the attempt: {r}"
    );
    let ck = r["checkpoint_update"]
        .as_i64()
        .expect("a checkpoint on stop");
    assert_eq!(ck, r["updates_done"].as_i64().unwrap(), "{r}");
    // The stop's own checkpoint (checkpoint_every is 50), long before the end.
    assert!(ck < 400, "the run was not stopped: {r}");
    let curve = get_json(&format!("{}/api/runs/{run}/curve", s.url));
    assert_eq!(
        curve.as_array().unwrap().len() as i64,
        ck,
        "the curve reaches the checkpoint, each update once"
    );
    let _ = std::fs::remove_dir_all(&data);
}

/// Claims the next run over HTTP as a worker: (run, lease).
fn claim(s: &Server) -> (i64, String) {
    let (status, text) = call(
        "post",
        &format!("{}/api/worker/claim", s.url),
        Some(&s.token("worker")),
        Some(json!({ "worker": "test" }).to_string().as_bytes()),
    );
    assert_eq!(status, 200, "{text}");
    let c: Value = serde_json::from_str(&text).unwrap();
    (
        c["run"].as_i64().unwrap(),
        c["lease"].as_str().unwrap().to_string(),
    )
}

/// (status, body) of a checkpoint upload under `lease`.
fn call_with_lease(url: &str, token: &str, lease: &str, body: &[u8]) -> (u16, String) {
    let mut resp = agent()
        .put(url)
        .header("Authorization", &format!("Bearer {token}"))
        .header(protocol::LEASE_HEADER, lease)
        .header("Content-Type", "application/octet-stream")
        .send(body)
        .expect("the server answers");
    let status = resp.status().as_u16();
    (status, resp.body_mut().read_to_string().unwrap_or_default())
}

fn worker_post(s: &Server, path: &str, body: Value) -> (u16, Value) {
    let (status, text) = call(
        "post",
        &format!("{}{path}", s.url),
        Some(&s.token("worker")),
        Some(body.to_string().as_bytes()),
    );
    (status, serde_json::from_str(&text).unwrap_or(Value::Null))
}

/// The server checks what a worker claims: a run completes only with every
/// update logged and every episode of its evaluation stored, and a
/// checkpoint must be one, of the update it names, within the run.
#[test]
fn a_workers_claims_are_checked_before_they_are_stored() {
    let data = temp_dir("claims");
    let s = Server::start(&data, 60, "127.0.0.1:0");
    submit(&s, &["flat"], &[1], &[]);
    let (run, lease) = claim(&s);
    let complete = format!("/api/worker/runs/{run}/complete");
    let (status, e) = worker_post(&s, &complete, json!({ "lease": lease }));
    assert_eq!(status, 409, "{e}");
    assert!(
        e["error"]
            .as_str()
            .unwrap()
            .contains("0 of its 3 updates are logged"),
        "{e}"
    );
    let curve = format!("/api/worker/runs/{run}/curve");
    let rows = json!([update_row(1), update_row(2), update_row(3)]);
    assert_eq!(
        worker_post(&s, &curve, json!({ "lease": lease, "rows": rows })).0,
        200
    );
    let (status, e) = worker_post(&s, &complete, json!({ "lease": lease }));
    assert_eq!(status, 409, "{e}");
    assert!(
        e["error"].as_str().unwrap().contains("episodes are stored"),
        "{e}"
    );
    let put = |update: &str, body: &[u8]| {
        let (status, text) = call_with_lease(
            &format!("{}/api/worker/runs/{run}/checkpoint?update={update}", s.url),
            &s.token("worker"),
            &lease,
            body,
        );
        (status, text)
    };
    let (status, text) = put("2", b"ck");
    assert_eq!(status, 422, "{text}");
    assert!(text.contains("not a safetensors file"), "{text}");
    let (status, text) = put(&i64::MAX.to_string(), b"ck");
    assert_eq!(status, 422, "{text}");
    assert_eq!(
        get_json(&format!("{}/api/runs/{run}", s.url))["status"],
        "running",
        "nothing was completed or stored"
    );
    // A lease the run had, once it is released, is told apart from one it never had.
    let release = format!("/api/worker/runs/{run}/release");
    assert_eq!(worker_post(&s, &release, json!({ "lease": lease })).0, 200);
    let heartbeat = format!("/api/worker/runs/{run}/heartbeat");
    let (status, e) = worker_post(&s, &heartbeat, json!({ "lease": lease }));
    assert_eq!(status, 409, "{e}");
    assert!(
        e["error"].as_str().unwrap().contains("no longer the run's"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&data);
}

/// A worker's rerun recording is stored under its lease if it is an
/// `.rrd` stream of a known protocol, listed, and handed back byte for
/// byte as a download; what is refused leaves nothing behind.
#[test]
fn a_rerun_recording_is_stored_listed_and_downloaded_whole() {
    let data = temp_dir("recording");
    let s = Server::start(&data, 60, "127.0.0.1:0");
    submit(&s, &["flat"], &[1], &[]);
    let (run, lease) = claim(&s);
    let put = |query: &str, lease: &str, body: &[u8]| {
        call_with_lease(
            &format!("{}/api/worker/runs/{run}/recording{query}", s.url),
            &s.token("worker"),
            lease,
            body,
        )
    };
    let rrd: Vec<u8> = b"RRF2"
        .iter()
        .copied()
        .chain((0..5000u32).map(|i| i as u8))
        .collect();
    for (query, lease, body, status, needle) in [
        (
            "?protocol=fixed_speed&speed=1",
            lease.as_str(),
            &b"{}"[..],
            422,
            "body: not a rerun recording",
        ),
        (
            "?protocol=moonwalk&speed=1",
            lease.as_str(),
            &rrd[..],
            422,
            "protocol: `moonwalk`",
        ),
        (
            "?speed=1",
            lease.as_str(),
            &rrd[..],
            422,
            "protocol: missing",
        ),
        (
            "?protocol=fixed_speed&speed=fast",
            lease.as_str(),
            &rrd[..],
            422,
            "speed: `fast`",
        ),
        (
            "?protocol=fixed_speed&speed=1",
            "stale",
            &rrd[..],
            409,
            "lease",
        ),
    ] {
        let (got, text) = put(query, lease, body);
        assert_eq!(got, status, "{query}: {text}");
        assert!(text.contains(needle), "{query}: {text}");
    }
    let list = format!("{}/api/runs/{run}/recordings", s.url);
    assert_eq!(
        get_json(&list),
        json!([]),
        "a refused upload stores nothing"
    );
    let (status, text) = put("?protocol=fixed_speed&speed=1", &lease, &rrd);
    assert_eq!(status, 200, "{text}");
    let (status, text) = put("?protocol=forward_phase", &lease, &rrd[..100]);
    assert_eq!(status, 200, "{text}");
    assert_eq!(
        get_json(&list),
        json!([
            {"protocol": "fixed_speed", "speed": 1.0, "bytes": rrd.len()},
            {"protocol": "forward_phase", "speed": 0.0, "bytes": 100},
        ])
    );
    let mut resp = agent()
        .get(&format!(
            "{}/api/runs/{run}/recording?protocol=fixed_speed&speed=1",
            s.url
        ))
        .call()
        .expect("the server answers");
    assert_eq!(resp.status().as_u16(), 200);
    assert_eq!(
        resp.headers()["content-disposition"],
        format!("attachment; filename=\"run-{run}-fixed_speed-1.rrd\"")
    );
    let mut got = Vec::new();
    std::io::Read::read_to_end(&mut resp.body_mut().as_reader(), &mut got).unwrap();
    assert_eq!(got, rrd, "the download is the upload");
    let _ = std::fs::remove_dir_all(&data);
}

/// An upload without the token is refused from its headers: the server
/// does not read (or hold) the 256 MB it announces.
#[test]
fn an_unauthenticated_upload_is_refused_before_its_body_is_read() {
    use std::io::{Read, Write};
    let data = temp_dir("unauth");
    let s = Server::start(&data, 60, "127.0.0.1:0");
    let pid = s.child.id();
    let hwm = || -> u64 {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
        status
            .lines()
            .find_map(|l| l.strip_prefix("VmHWM:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .unwrap()
    };
    let before = hwm();
    let addr = s.url.trim_start_matches("http://");
    let mut conn = std::net::TcpStream::connect(addr).unwrap();
    conn.set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let len = 256usize << 20;
    write!(
        conn,
        "PUT /api/worker/runs/1/checkpoint?update=1 HTTP/1.1\r\nHost: {addr}\r\n\
         Content-Type: application/octet-stream\r\nContent-Length: {len}\r\n\r\n"
    )
    .unwrap();
    // Send what the server takes (it may close the connection early).
    let chunk = vec![0u8; 1 << 20];
    for _ in 0..(len >> 20) {
        if conn.write_all(&chunk).is_err() {
            break;
        }
    }
    let mut answer = String::new();
    let _ = conn.read_to_string(&mut answer);
    assert!(answer.starts_with("HTTP/1.1 401"), "{answer}");
    let grown_mb = hwm().saturating_sub(before) / 1024;
    assert!(
        grown_mb < 64,
        "the server's peak memory grew by {grown_mb} MB"
    );
    let _ = std::fs::remove_dir_all(&data);
}

/// Refusals that axum makes itself (a method the route lacks, a body over
/// its limit, a query it cannot read) answer the documented JSON error too.
#[test]
fn every_refusal_is_a_json_error() {
    let data = temp_dir("refusals");
    let s = Server::start(&data, 60, "127.0.0.1:0");
    let study = submit(&s, &["flat"], &[1], &[]);
    let big = vec![b' '; protocol::MAX_JSON_BODY + 1];
    // (method, URL, token, body, status)
    type Case<'a> = (&'a str, String, Option<String>, Option<&'a [u8]>, u16);
    let cases: Vec<Case> = vec![
        (
            "get",
            format!("{}/api/worker/claim", s.url),
            None,
            None,
            405,
        ),
        (
            "post",
            format!("{}/api/worker/runs/1/episodes", s.url),
            Some(s.token("worker")),
            Some(&big),
            413,
        ),
        (
            "get",
            format!(
                "{}/api/studies/{study}/tables/summary?format=csv&format=latex",
                s.url
            ),
            None,
            None,
            400,
        ),
        (
            "get",
            format!("{}/api/runs?study=1&study=2", s.url),
            None,
            None,
            400,
        ),
    ];
    for (method, url, token, body, want) in cases {
        let (status, text) = call(method, &url, token.as_deref(), body);
        assert_eq!(status, want, "{method} {url}: {text}");
        let e: Value = serde_json::from_str(&text)
            .unwrap_or_else(|_| panic!("{method} {url}: not the JSON error: {text:?}"));
        assert!(!e["error"].as_str().unwrap().is_empty(), "{text}");
    }
    let _ = std::fs::remove_dir_all(&data);
}

/// Sends `partial` (a request that stops halfway) to a server started with
/// a 1 s request deadline, and reads until the server closes the
/// connection: (what it answered, how long that took). Also checks that the
/// server still answers others.
fn stall(name: &str, partial: impl Fn(&Server) -> String) -> (String, Duration) {
    use std::io::{Read, Write};
    let data = temp_dir(name);
    let s = Server::start_with(
        &data,
        60,
        "127.0.0.1:0",
        &["--request-timeout-seconds", "1"],
    );
    let mut conn = std::net::TcpStream::connect(s.addr()).unwrap();
    conn.set_read_timeout(Some(Duration::from_secs(20)))
        .unwrap();
    conn.write_all(partial(&s).as_bytes()).unwrap();
    let started = std::time::Instant::now();
    let mut answer = Vec::new();
    let _ = conn.read_to_end(&mut answer);
    let waited = started.elapsed();
    assert_eq!(
        call("get", &format!("{}/api/health", s.url), None, None).0,
        200,
        "the server still answers others"
    );
    let _ = std::fs::remove_dir_all(&data);
    (String::from_utf8_lossy(&answer).into_owned(), waited)
}

/// A client that stops halfway through its body is answered 408 (JSON) at
/// the request deadline and its connection closed.
#[test]
fn a_stalled_request_is_cut_off_at_its_deadline() {
    let (answer, waited) = stall("stall", |s| {
        format!(
            "POST /api/studies HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {}\r\n\
             Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n{{\"defin",
            s.token("submit")
        )
    });
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer:?}");
    assert!(answer.contains("\"error\""), "{answer}");
    assert!(
        waited < Duration::from_secs(10),
        "answered after {waited:?}"
    );
}

/// A client that stops halfway through its headers is cut off too (the
/// header-read timeout: the request deadline, at most 30 s).
#[test]
fn a_client_stalled_in_its_headers_is_cut_off() {
    let (_, waited) = stall("stall-headers", |_| {
        "GET /api/health HTTP/1.1\r\nHost: x\r\nX-Slow: ".to_string()
    });
    assert!(
        waited < Duration::from_secs(10),
        "the connection stayed open {waited:?}"
    );
}

/// A submission resent under its Idempotency-Key creates nothing more, and
/// list routes answer pages with the next page's cursor.
#[test]
fn idempotent_submissions_and_paged_lists() {
    let data = temp_dir("idem-sub");
    let s = Server::start(&data, 60, "127.0.0.1:0");
    let body = json!({
        "definition": std::fs::read_to_string(forward_toml()).unwrap(),
        "scale": "smoke",
        "conditions": ["flat"],
        "seeds": [1, 2, 3],
    })
    .to_string();
    let post = |key: &str, body: &str| -> (u16, Value) {
        let mut resp = agent()
            .post(&format!("{}/api/studies", s.url))
            .header("Authorization", &format!("Bearer {}", s.token("submit")))
            .header("Idempotency-Key", key)
            .header("Content-Type", "application/json")
            .send(body.as_bytes())
            .expect("the server answers");
        let status = resp.status().as_u16();
        let text = resp.body_mut().read_to_string().unwrap_or_default();
        (status, serde_json::from_str(&text).unwrap_or(Value::Null))
    };
    let (first, a) = post("sweep-1", &body);
    let (again, b) = post("sweep-1", &body);
    assert_eq!((first, again), (201, 200), "{a} {b}");
    assert_eq!(a, b);
    let (other, e) = post("sweep-1", &body.replace("[1,2,3]", "[4]"));
    assert_eq!(other, 422, "{e}");
    assert!(
        e["error"]
            .as_str()
            .unwrap()
            .contains("different submission"),
        "{e}"
    );
    assert_eq!(
        get_json(&format!("{}/api/studies", s.url))
            .as_array()
            .unwrap()
            .len(),
        1
    );
    // Pages of two runs: 1–2, then 3.
    let mut resp = agent()
        .get(&format!("{}/api/runs?limit=2", s.url))
        .call()
        .unwrap();
    let next = resp
        .headers()
        .get("x-next-page")
        .unwrap()
        .to_str()
        .unwrap()
        .to_string();
    let page: Value = serde_json::from_str(&resp.body_mut().read_to_string().unwrap()).unwrap();
    assert_eq!(page.as_array().unwrap().len(), 2);
    let rest = get_json(&format!("{}/api/runs?limit=2&{next}", s.url));
    assert_eq!(rest.as_array().unwrap().len(), 1, "{next}: {rest}");
    assert_eq!(
        call("get", &format!("{}/api/runs?limit=0", s.url), None, None).0,
        422
    );
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn a_resent_batch_is_stored_once() {
    let data = temp_dir("idem");
    let s = Server::start(&data, 60, "127.0.0.1:0");
    submit(&s, &["flat"], &[1], &[]);
    let (run, lease) = claim(&s);
    let rows = json!([update_row(1), update_row(2)]);
    let path = format!("/api/worker/runs/{run}/curve");
    let first = worker_post(&s, &path, json!({ "lease": lease, "rows": rows }));
    let again = worker_post(&s, &path, json!({ "lease": lease, "rows": rows }));
    assert_eq!(first, (200, json!({ "stored": 2, "sent": 2 })));
    assert_eq!(again, (200, json!({ "stored": 0, "sent": 2 })));
    let ep = json!([{ "protocol": "fixed_speed", "speed": 1.0, "episode": 0, "record": episode_record() }]);
    let path = format!("/api/worker/runs/{run}/episodes");
    assert_eq!(
        worker_post(&s, &path, json!({ "lease": lease, "rows": ep })).1["stored"],
        1
    );
    assert_eq!(
        worker_post(&s, &path, json!({ "lease": lease, "rows": ep })).1["stored"],
        0
    );
    assert_eq!(
        get_json(&format!("{}/api/runs/{run}/curve", s.url))
            .as_array()
            .unwrap()
            .len(),
        2
    );
    assert_eq!(
        get_json(&format!("{}/api/runs/{run}/episodes", s.url))
            .as_array()
            .unwrap()
            .len(),
        1
    );
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn failed_attempts_are_retried_then_the_run_fails_with_the_reason() {
    let data = temp_dir("fail");
    let s = Server::start(&data, 60, "127.0.0.1:0");
    let study = submit(&s, &["flat", "flat-vb"], &[1], &[]);
    // Attempts 1 and 2 go back to the queue; attempt 3 (the default limit) fails the run.
    for attempt in 1..=3 {
        let (run, lease) = claim(&s);
        assert_eq!(run, runs(&s, study)[0]["id"].as_i64().unwrap());
        let reason = format!("non-finite loss at update 7 (attempt {attempt})");
        let (status, r) = worker_post(
            &s,
            &format!("/api/worker/runs/{run}/fail"),
            json!({ "lease": lease, "reason": reason }),
        );
        assert_eq!(status, 200, "{r}");
        let want = if attempt < 3 { "queued" } else { "failed" };
        assert_eq!(r["status"], want, "{r}");
        assert!(r["error"].as_str().unwrap().contains(&reason), "{r}");
    }
    // A permanent failure (a definition this worker cannot run) fails at once.
    let (run, lease) = claim(&s);
    let (_, r) = worker_post(
        &s,
        &format!("/api/worker/runs/{run}/fail"),
        json!({ "lease": lease, "reason": "unknown robot", "permanent": true }),
    );
    assert_eq!(
        (r["status"].as_str(), r["attempts"].as_i64()),
        (Some("failed"), Some(1)),
        "{r}"
    );
    // Its lease is spent: a late report is refused, not applied.
    let (status, _) = worker_post(
        &s,
        &format!("/api/worker/runs/{run}/complete"),
        json!({ "lease": lease }),
    );
    assert_eq!(status, 409);
    // Retry puts it back with fresh attempts.
    let (status, text) = call(
        "post",
        &format!("{}/api/runs/{run}/retry", s.url),
        Some(&s.token("submit")),
        None,
    );
    assert_eq!(status, 200, "{text}");
    let r: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        (r["status"].as_str(), r["attempts"].as_i64()),
        (Some("queued"), Some(0)),
        "{r}"
    );
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn a_run_the_machine_cannot_hold_fails_with_the_reason_and_the_worker_goes_on() {
    // Eight layers of 4,096 units pass the settings' bounds, but the
    // networks and their optimiser state need about 4 GB: under a 1 GB
    // limit the allocation fails, and Rust aborts the process that made it.
    let data = temp_dir("oom");
    let s = Server::start(&data, 30, "127.0.0.1:0");
    let huge = format!("mlp_hidden=[{}]", ["4096"; 8].join(","));
    let study = submit(&s, &["flat"], &[1], &[&huge]);
    let log = data.join("worker.log");
    let mut reaper = Reaper(vec![s.worker_with(
        &data.join("w"),
        &log,
        &["--memory-limit-mb", "1024"],
    )]);
    wait_until_or(
        "the run to fail",
        Duration::from_secs(120),
        || runs(&s, study)[0]["status"] == "failed",
        || format!("{}\n{}", runs(&s, study)[0], log_tail(&log, 30)),
    );
    let r = &runs(&s, study)[0];
    let reason = r["error"].as_str().unwrap();
    assert!(
        reason.contains("the training process was aborted")
            && reason.contains("memory allocation of"),
        "{r}"
    );
    assert_eq!(r["attempts"], 3, "retried as any failure is: {r}");
    // The same worker process trains the next run to the end.
    assert!(reaper.0[0].try_wait().unwrap().is_none(), "the worker died");
    let next = submit(&s, &["flat"], &[2], &[]);
    wait_until_or(
        "the next run to succeed",
        Duration::from_secs(120),
        || runs(&s, next)[0]["status"] == "succeeded",
        || format!("{}\n{}", runs(&s, next)[0], log_tail(&log, 30)),
    );
    assert!(reaper.0[0].try_wait().unwrap().is_none(), "the worker died");
    let _ = std::fs::remove_dir_all(&data);
}

#[test]
fn a_cancelled_run_tells_its_worker_and_refuses_its_results() {
    let data = temp_dir("cancel");
    let s = Server::start(&data, 60, "127.0.0.1:0");
    submit(&s, &["flat"], &[1], &[]);
    let (run, lease) = claim(&s);
    let (status, text) = call(
        "post",
        &format!("{}/api/runs/{run}/cancel", s.url),
        Some(&s.token("submit")),
        None,
    );
    assert_eq!(status, 200, "{text}");
    let (status, hb) = worker_post(
        &s,
        &format!("/api/worker/runs/{run}/heartbeat"),
        json!({ "lease": lease }),
    );
    assert_eq!(
        (status, hb["cancelled"].as_bool()),
        (200, Some(true)),
        "{hb}"
    );
    let (status, e) = worker_post(
        &s,
        &format!("/api/worker/runs/{run}/curve"),
        json!({ "lease": lease, "rows": [update_row(1)] }),
    );
    assert_eq!(status, 409, "{e}");
    assert!(e["error"].as_str().unwrap().contains("cancelled"), "{e}");
    // Cancelling twice is refused: it has already ended.
    let (status, _) = call(
        "post",
        &format!("{}/api/runs/{run}/cancel", s.url),
        Some(&s.token("submit")),
        None,
    );
    assert_eq!(status, 409);
    assert_eq!(
        get_json(&format!("{}/api/runs/{run}", s.url))["status"],
        "cancelled"
    );
    let _ = std::fs::remove_dir_all(&data);
}

/// A traversal's recovery with these totals (the other fields plausible).
fn recovery(work_pos: f64, work_neg: f64, distance: f64) -> Value {
    json!({
        "steps": 500, "seconds": 10.0, "distance": distance, "true_distance": null,
        "recovered_fraction": null, "logged_contact": true, "work_pos": work_pos,
        "work_neg": work_neg, "cot": null, "cot_pos": null, "speed": distance / 10.0
    })
}

#[test]
fn hardware_traversals_are_stored_whole_or_not_at_all_and_fill_table_hardware() {
    let data = temp_dir("hardware");
    let s = Server::start(&data, 60, "127.0.0.1:0");
    let (status, text) = call(
        "post",
        &format!("{}/api/studies", s.url),
        Some(&s.token("submit")),
        Some(
            json!({ "definition": std::fs::read_to_string(omni_toml()).unwrap(),
                    "scale": "smoke", "seeds": [1] })
            .to_string()
            .as_bytes(),
        ),
    );
    assert_eq!(status, 201, "{text}");
    let study = serde_json::from_str::<Value>(&text).unwrap()["study"]
        .as_i64()
        .unwrap();
    let url = format!("{}/api/studies/{study}/traversals", s.url);
    let post = |rows: Value| {
        let (status, text) = call(
            "post",
            &url,
            Some(&s.token("submit")),
            Some(json!({ "rows": rows }).to_string().as_bytes()),
        );
        (status, serde_json::from_str::<Value>(&text).unwrap())
    };
    let row = |condition: &str, direction: &str, name: &str, w: (f64, f64, f64)| {
        json!({ "condition": condition, "direction": direction, "name": name,
                "recovery": recovery(w.0, w.1, w.2) })
    };
    // Refused whole, naming the row and field: nothing is stored.
    for (rows, field) in [
        (
            json!([row("baseline", "up", "a.csv", (1.0, 1.0, 5.0))]),
            "rows[0].direction",
        ),
        (
            json!([
                row("baseline", "forward", "a.csv", (1.0, 1.0, 5.0)),
                row("nope", "forward", "b.csv", (1.0, 1.0, 5.0))
            ]),
            "rows[1].condition",
        ),
        (
            json!([row("baseline", "forward", "a.csv", (-1.0, 1.0, 5.0))]),
            "rows[0].recovery.work_pos",
        ),
        (
            json!([row("baseline", "forward", "a\u{0}.csv", (1.0, 1.0, 5.0))]),
            "rows[0].name",
        ),
        (json!([]), "rows"),
    ] {
        let (status, e) = post(rows);
        assert_eq!(status, 422, "{e}");
        assert_eq!(e["field"], field, "{e}");
    }
    assert_eq!(get_json(&url), json!([]));
    // Stored, then a second import of the same rows is a no-op.
    let rows = json!([
        row("baseline", "forward", "b1.csv", (300.0, 100.0, 6.0)),
        row("baseline", "forward", "b2.csv", (260.0, 140.0, 8.0)),
        row("ours", "forward", "o1.csv", (200.0, 100.0, 7.0)),
        row("baseline-amp", "lateral", "ba.csv", (100.0, 50.0, 5.0)),
        row("ours-amp", "lateral", "oa.csv", (90.0, 40.0, 5.0)),
    ]);
    let (status, v) = post(rows.clone());
    assert_eq!(
        (status, &v["stored"], &v["already_stored"]),
        (201, &json!(5), &json!(0)),
        "{v}"
    );
    let (status, v) = post(rows);
    assert_eq!(
        (status, &v["stored"], &v["already_stored"]),
        (200, &json!(0), &json!(5)),
        "{v}"
    );
    assert_eq!(get_json(&url).as_array().unwrap().len(), 5);
    // Table hardware pools each cell: ΣW / (m g Σd), ΔCoT = (B − O) / B.
    let csv = call(
        "get",
        &format!("{}/api/studies/{study}/tables/hardware?format=csv", s.url),
        None,
        None,
    )
    .1;
    let lines: Vec<&str> = csv.lines().collect();
    assert!(lines[0].contains("5 traversals, 31 m"), "{csv}");
    assert_eq!(lines.len(), 4, "{csv}");
    let mg = 33.34 * 9.81;
    let cells = |line: &str| -> Vec<String> { line.split(',').map(str::to_string).collect() };
    let forward = cells(lines[2]);
    assert_eq!(&forward[..2], ["No", "Forward"], "{csv}");
    let (b, o) = (800.0 / (mg * 14.0), 300.0 / (mg * 7.0));
    let close = |cell: &str, want: f64| {
        let got: f64 = cell.parse().unwrap();
        assert!(
            (got - want).abs() < 1e-3 * want.abs().max(1.0),
            "{got} vs {want}: {csv}"
        );
    };
    close(&forward[2], b);
    close(&forward[3], o);
    close(&forward[4], 100.0 * (b - o) / b);
    close(
        &forward[5],
        100.0 * (560.0 / 14.0 - 200.0 / 7.0) / (560.0 / 14.0),
    );
    assert_eq!(&forward[6..8], ["2", "1"], "{csv}");
    let lateral = cells(lines[3]);
    assert_eq!(&lateral[..2], ["Yes", "Lateral"], "{csv}");
    close(&lateral[4], 100.0 * (150.0 - 130.0) / 150.0);
    // With rows, Table hardware sets its AMP levels as \multirow: compiled.
    assert_every_table_compiles(&s, study);

    // `pdwlab hardware import`: a log with one bad cell among good ones is
    // refused naming its file, row and column, and none of them is stored.
    let model = sim::model::Model::resolve(&sim::Robot::by_name("g1_sagittal").unwrap()).unwrap();
    let n = 100;
    let q0: Vec<f64> = model.actuators.iter().map(|a| a.default_q).collect();
    let tr = locomotion::hardware::Traversal {
        t: (0..n).map(|i| i as f64 * 0.02).collect(),
        cmd: vec![[1.0, 0.0, 0.0]; n],
        q: (0..n)
            .map(|i| {
                let mut q = q0.clone();
                q[3] += 0.3 * (i as f64 * 0.1).sin();
                q
            })
            .collect(),
        dq: vec![vec![0.5; q0.len()]; n],
        tau: vec![vec![2.0; q0.len()]; n],
        quat: vec![[0.0, 0.0, 0.0, 1.0]; n],
        gyro: vec![[0.0; 3]; n],
        acc: vec![[0.0, 0.0, 9.81]; n],
        contact: Some(vec![[false, true]; n]),
        truth: None,
    };
    let mut text = Vec::new();
    locomotion::hardware::write_csv(&mut text, &tr, &model).unwrap();
    let text = String::from_utf8(text).unwrap();
    let good = data.join("good.csv");
    let bad = data.join("bad.csv");
    std::fs::write(&good, &text).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut cells: Vec<String> = lines[5].split(',').map(str::to_string).collect();
    cells[15] = "abc".into(); // q.left_knee_joint
    lines[5] = cells.join(",");
    std::fs::write(&bad, lines.join("\n")).unwrap();
    let import = |files: &[&std::path::Path]| {
        let mut cmd = Command::new(BIN);
        cmd.args(["hardware", "import", "--study", &study.to_string()])
            .args(["--condition", "ours", "--direction", "backward"])
            .args([
                "--robot",
                "g1_sagittal",
                "--rise-s",
                "0.1",
                "--end-margin-s",
                "0.1",
            ])
            .args(["--server", &s.url, "--data", data.to_str().unwrap()])
            .args(files);
        cmd.output().unwrap()
    };
    let out = import(&[&good, &bad]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("bad.csv: row 6: q.left_knee_joint: `abc` is not a finite number"),
        "{err}"
    );
    assert_eq!(
        get_json(&url).as_array().unwrap().len(),
        5,
        "nothing stored"
    );
    let out = import(&[&good]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stored = get_json(&url);
    let last = &stored.as_array().unwrap()[5];
    assert_eq!(
        (&last["condition"], &last["direction"], &last["name"]),
        (&json!("ours"), &json!("backward"), &json!("good.csv"))
    );
    assert!(
        last["recovery"]["distance"].as_f64().unwrap() > 0.05,
        "{last}"
    );
    let _ = std::fs::remove_dir_all(&data);
}
