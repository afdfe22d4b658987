//! The dashboard in a real browser: Debian's chromium, driven by
//! playwright-core (`web/tests/dashboard.mjs`), against a real server and
//! real workers running a `smoke`-scale study.
//!
//! Needs `/usr/bin/chromium` (or `$CHROMIUM`), Node.js and
//! `web/tests/node_modules` (`npm ci --prefix web/tests`). Where they are
//! missing the test says so and passes, unless `PDWLAB_BROWSER_TESTS=1`
//! (set by `.ci/run`, which installs them) makes it fail instead.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use common::*;

fn web_tests() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../web/tests")
}

/// What is missing to run a browser, if anything.
fn missing() -> Option<String> {
    let chromium = std::env::var("CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
    if !Path::new(&chromium).exists() {
        return Some(format!("{chromium} (apt install chromium)"));
    }
    if Command::new("node").arg("--version").output().is_err() {
        return Some("node".into());
    }
    if !web_tests().join("node_modules/playwright-core").exists() {
        return Some("playwright-core (npm ci --prefix web/tests)".into());
    }
    None
}

fn node(args: &[&str]) {
    let out = Command::new("node")
        .arg(web_tests().join("dashboard.mjs"))
        .args(args)
        .output()
        .expect("node runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    print!("{stdout}");
    assert!(
        out.status.success(),
        "browser test {}:\n{stdout}\n{stderr}",
        args[0]
    );
}

#[test]
fn the_dashboard_shows_progress_live_and_its_figures_and_downloads_match_the_export() {
    if let Some(what) = missing() {
        assert!(
            std::env::var("PDWLAB_BROWSER_TESTS").as_deref() != Ok("1"),
            "PDWLAB_BROWSER_TESTS=1 but {what} is missing"
        );
        eprintln!("skipped: {what} is missing");
        return;
    }
    let data = temp_dir("browser");
    let s = Server::start(&data, 30, "127.0.0.1:0");
    // Pose traces on (off at smoke), for the run page's stride viewer.
    let study = submit(
        &s,
        &["flat", "flat-vb", "slope-vb-pw"],
        &[1, 2],
        &["gait_trace=true"],
    )
    .to_string();
    // Queued runs, then one advanced by hand through the worker API.
    node(&["progress", &s.url, &study, &s.token("worker")]);
    // Real workers finish the study.
    let work = data.join("work");
    let _workers = Reaper(vec![s.worker(&work, &data.join("worker.log"))]);
    wait_until("the study to finish", Duration::from_secs(120), || {
        all_ended(&s, study.parse().unwrap())
    });
    // Hardware traversals imported with the study: Table hardware has a row
    // (Flat against Flat + VB, the first condition with the curriculum),
    // Fig. hardware_improvement its bars, and the page lists them.
    let rows: Vec<serde_json::Value> = [
        ("flat", "a.csv", 6.0),
        ("flat", "b.csv", 7.0),
        ("flat-vb", "c.csv", 8.0),
    ]
    .iter()
    .map(|(condition, name, d)| {
        serde_json::json!({ "condition": condition, "direction": "forward", "name": name,
                "recovery": { "steps": 500, "seconds": 10.0, "distance": d, "true_distance": null,
                    "recovered_fraction": null, "logged_contact": true, "work_pos": 150.0,
                    "work_neg": 60.0, "cot": 0.4, "cot_pos": 0.3, "speed": d / 10.0 } })
    })
    .collect();
    let (status, text) = call(
        "post",
        &format!("{}/api/studies/{study}/traversals", s.url),
        Some(&s.token("submit")),
        Some(serde_json::json!({ "rows": rows }).to_string().as_bytes()),
    );
    assert_eq!(status, 201, "{text}");
    // What `pdwlab export` prints, for the downloads to be compared with.
    let exports = data.join("exports");
    std::fs::create_dir_all(&exports).unwrap();
    let tables = get_json(&format!("{}/api/studies/{study}/tables", s.url));
    for t in tables.as_array().unwrap() {
        let name = t["name"].as_str().unwrap();
        for format in ["csv", "latex"] {
            let out = Command::new(BIN)
                .args(["export", "--server", &s.url, "--study", &study])
                .args(["--table", name, "--format", format])
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            std::fs::write(exports.join(format!("{name}.{format}")), &out.stdout).unwrap();
        }
    }
    // Screenshots stay for a person to look at when PDWLAB_SCREENSHOTS names a folder.
    let shots = std::env::var("PDWLAB_SCREENSHOTS")
        .map(PathBuf::from)
        .unwrap_or_else(|_| data.join("shots"));
    std::fs::create_dir_all(&shots).unwrap();
    node(&[
        "results",
        &s.url,
        &study,
        exports.to_str().unwrap(),
        shots.to_str().unwrap(),
    ]);
    drop(s);
    let _ = std::fs::remove_dir_all(&data);
}
