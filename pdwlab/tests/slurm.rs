//! `pdwlab slurm` on a real one-node Slurm cluster
//! (`deploy/slurm/test-cluster.sh start`): a job array of workers finishes
//! a smoke study; a task sent SIGTERM mid-run (as preemption does)
//! checkpoints and releases its run, which another task of the array
//! resumes; a task that reaches its `--time` limit does the same, and a
//! later job resumes the run. Every resumed run's curve holds each update
//! exactly once.
//!
//! Needs a Slurm that answers `sinfo` with an idle node. Where there is
//! none the test says so and passes, unless `PDWLAB_SLURM_TESTS=1` (set by
//! `.ci/run` once the cluster script has started one) makes it fail.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use common::*;

/// Why Slurm cannot be used here, if it cannot.
fn missing() -> Option<String> {
    let out = Command::new("sinfo").args(["-h", "-o", "%t"]).output();
    match out {
        Err(_) => {
            Some("sinfo (deploy/slurm/test-cluster.sh start installs and starts Slurm)".into())
        }
        Ok(o) => {
            let states = String::from_utf8_lossy(&o.stdout);
            (!states.lines().any(|s| matches!(s.trim(), "idle" | "mix")))
                .then(|| format!("an idle Slurm node (sinfo says {:?})", states.trim()))
        }
    }
}

fn run_cmd(cmd: &mut Command) -> String {
    let out = cmd.output().expect("the command runs");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    );
    assert!(out.status.success(), "{cmd:?}:\n{stdout}\n{stderr}");
    stdout
}

/// Writes the array script for `study` into `dir` and submits it from
/// there; the job id.
fn sbatch(s: &Server, dir: &Path, study: i64, array: usize, time: &str, signal_s: u32) -> String {
    let script = run_cmd(Command::new(BIN).args([
        "slurm",
        "--study",
        &study.to_string(),
        "--array",
        &array.to_string(),
        "--server",
        &s.url,
        "--threads",
        "1",
        "--time",
        time,
        "--signal-seconds",
        &signal_s.to_string(),
        "--token-file",
        dir.join("worker-token").to_str().unwrap(),
    ]));
    assert!(script.contains("#SBATCH --signal=B:TERM@"), "{script}");
    let path = dir.join(format!("study-{study}.sbatch"));
    std::fs::write(&path, script).unwrap();
    run_cmd(
        Command::new("sbatch")
            .arg("--parsable")
            .arg(&path)
            .current_dir(dir),
    )
    .trim()
    .to_string()
}

/// The log of the array task whose worker claimed `run` at `attempt`.
fn task_log_claiming(dir: &Path, run: i64, attempt: i64) -> Option<(String, String)> {
    let needle = format!("run {run} claimed (attempt {attempt}");
    std::fs::read_dir(dir).ok()?.find_map(|e| {
        let path = e.ok()?.path();
        let name = path.file_name()?.to_str()?.to_string();
        let text = std::fs::read_to_string(&path).ok()?;
        (name.ends_with(".log") && text.contains(&needle)).then_some((name, text))
    })
}

/// Whether Slurm still lists a task of `job`.
fn job_in_queue(job: &str) -> bool {
    Command::new("squeue")
        .args(["--noheader", "--jobs", job, "--format=%i"])
        .output()
        .map(|o| !String::from_utf8_lossy(&o.stdout).trim().is_empty())
        .unwrap_or(false)
}

fn run_json(s: &Server, run: i64) -> serde_json::Value {
    get_json(&format!("{}/api/runs/{run}", s.url))
}

#[test]
fn a_slurm_job_array_runs_a_study_and_a_signalled_task_s_run_resumes_in_another() {
    if let Some(what) = missing() {
        assert!(
            std::env::var("PDWLAB_SLURM_TESTS").as_deref() != Ok("1"),
            "PDWLAB_SLURM_TESTS=1 but {what} is missing"
        );
        eprintln!("skipped: {what} is missing");
        return;
    }
    let dir = temp_dir("slurm");
    let data = dir.join("data");
    let s = Server::start(&data, 5, "127.0.0.1:0");
    let token = dir.join("worker-token");
    std::fs::write(&token, s.token("worker")).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    let long = Duration::from_secs(600);
    // What a failure prints: the runs, the queue, each task's log.
    let describe = |study: i64| -> String {
        let mut logs = Vec::new();
        for e in std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()) {
            if e.file_name().to_string_lossy().ends_with(".log") {
                logs.push(format!(
                    "{}:\n{}",
                    e.path().display(),
                    log_tail(&e.path(), 15)
                ));
            }
        }
        let squeue = Command::new("squeue")
            .output()
            .map(|o| o.stdout)
            .unwrap_or_default();
        format!(
            "runs: {:?}\nsqueue: {}\n{}",
            runs(&s, study),
            String::from_utf8_lossy(&squeue),
            logs.join("\n")
        )
    };

    // 1. Two tasks, two runs: the study completes.
    let study = submit(&s, &["flat"], &[1, 2], &["updates=3"]);
    let job = sbatch(&s, &dir, study, 2, "00:05:00", 120);
    eprintln!("study {study}: job {job}");
    wait_until_or(
        "the first study",
        long,
        || all_ended(&s, study),
        || describe(study),
    );
    for r in runs(&s, study) {
        assert_eq!(r["status"], "succeeded", "{r}");
    }
    // Its tasks exit once a claim finds nothing queued; until then they
    // would take the next study's runs (as workers of the server may), and
    // that study's logs would not be where the checks below look.
    wait_until_or(
        "the first job's tasks to exit",
        long,
        || !job_in_queue(&job),
        || describe(study),
    );

    // 2. Preemption: SIGTERM to the batch shell of the task holding run A.
    // It checkpoints and releases A; the other task, once its own run is
    // done, resumes A from that checkpoint.
    let updates = 8000;
    let study = submit(
        &s,
        &["flat"],
        &[3, 4],
        &[&format!("updates={updates}"), "checkpoint_every=200"],
    );
    let job = sbatch(&s, &dir, study, 2, "00:10:00", 120);
    let ids: Vec<i64> = runs(&s, study)
        .iter()
        .map(|r| r["id"].as_i64().unwrap())
        .collect();
    let a = ids[0];
    wait_until_or(
        "run A's first checkpoints",
        long,
        || run_json(&s, a)["checkpoint_update"].as_i64().unwrap_or(0) >= 400,
        || describe(study),
    );
    let (log_a, _) = task_log_claiming(&dir, a, 1).expect("a task's log names the claim");
    // pdwlab-STUDY-JOB_TASK.log → the array task JOB_TASK.
    let task = log_a
        .trim_end_matches(".log")
        .rsplit('-')
        .next()
        .unwrap()
        .to_string();
    eprintln!(
        "study {study}: job {job}; run {a} runs in task {task}: scancel --signal=TERM --batch {task}"
    );
    run_cmd(Command::new("scancel").args(["--signal=TERM", "--batch", &task]));
    wait_until_or(
        "both runs to end",
        long,
        || all_ended(&s, study),
        || describe(study),
    );
    let info = run_json(&s, a);
    assert_eq!(info["status"], "succeeded", "{info}");
    let logs: Vec<(String, String)> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.ok()?.path();
            let n = p.file_name()?.to_str()?.to_string();
            n.starts_with(&format!("pdwlab-{study}-"))
                .then(|| (n, std::fs::read_to_string(&p).unwrap_or_default()))
        })
        .collect();
    let (signalled, text) = logs.iter().find(|(n, _)| n == &log_a).unwrap();
    assert!(
        text.contains(&format!(
            "run {a}: stopped by a signal, checkpointed and released"
        )),
        "{signalled}:\n{text}"
    );
    let resumed = logs
        .iter()
        .find(|(n, t)| {
            n != signalled && t.contains(&format!("run {a} claimed (attempt 1, checkpoint Some("))
        })
        .unwrap_or_else(|| panic!("no other task resumed run {a}: {logs:?}"));
    eprintln!("run {a}: released by {signalled}, resumed by {}", resumed.0);
    for id in &ids {
        assert_curve_complete(&s, *id, updates);
    }
    wait_until_or(
        "the second job's tasks to exit",
        long,
        || !job_in_queue(&job),
        || describe(study),
    );

    // 3. The time limit: a one-minute task is signalled before its limit,
    // checkpoints and releases; a later job resumes the run.
    let updates = 40000;
    let study = submit(
        &s,
        &["flat"],
        &[5],
        &[&format!("updates={updates}"), "checkpoint_every=500"],
    );
    let job = sbatch(&s, &dir, study, 1, "00:01:00", 20);
    let b = runs(&s, study)[0]["id"].as_i64().unwrap();
    wait_until_or(
        "the time-limited task to release its run",
        long,
        || {
            let r = run_json(&s, b);
            r["status"] == "queued" && r["checkpoint_update"].as_i64().unwrap_or(0) > 0
                || r["status"] == "succeeded"
        },
        || describe(study),
    );
    let at_limit = run_json(&s, b);
    assert_eq!(
        at_limit["status"], "queued",
        "the run outlasted the time limit: {at_limit}"
    );
    let job2 = sbatch(&s, &dir, study, 1, "00:10:00", 120);
    eprintln!(
        "study {study}: job {job} released run {b} at update {} before its time limit; job {job2} resumes it",
        at_limit["checkpoint_update"]
    );
    wait_until_or(
        "the resumed run",
        long,
        || all_ended(&s, study),
        || describe(study),
    );
    let info = run_json(&s, b);
    assert_eq!(info["status"], "succeeded", "{info}");
    assert_curve_complete(&s, b, updates);
    let _ = std::fs::remove_dir_all(&dir);
}
