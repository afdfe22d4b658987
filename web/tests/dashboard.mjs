// Browser tests of the dashboard: Debian's chromium driven by playwright-core
// against a real `pdwlab serve`. Run by pdwlab/tests/browser.rs in two phases:
//
//   node dashboard.mjs progress URL STUDY WORKER_TOKEN
//     The study page lists every run as queued; a run claimed and advanced
//     through the worker API shows its progress without a page reload.
//   node dashboard.mjs results URL STUDY EXPORT_DIR SHOT_DIR
//     Once every run has succeeded: the grid shows them so, each results
//     figure is an <svg> with its series, every table is rendered, and each
//     CSV and LaTeX download equals `pdwlab export` (EXPORT_DIR/NAME.FORMAT);
//     the hardware traversals imported with the study are listed; the run
//     page's stride viewer plays its recorded episode, seeks, and marks the
//     recorded foot contacts; the study page puts two conditions' episodes of
//     one seed side by side. Screenshots of each page go to SHOT_DIR.
//
// Prints one line per check; exits 1 on the first failure.

import { chromium } from "playwright-core";
import { readFileSync } from "node:fs";
import { join } from "node:path";

const [phase, base, study, arg3, arg4] = process.argv.slice(2);

function check(cond, what) {
  if (!cond) {
    console.error(`FAIL: ${what}`);
    process.exit(1);
  }
  console.log(`ok: ${what}`);
}

async function json(path, opts) {
  const r = await fetch(base + path, opts);
  const body = await r.json();
  if (!r.ok) throw new Error(`${path}: ${r.status} ${JSON.stringify(body)}`);
  return body;
}

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  // The machine's network is closed: no background connections.
  args: [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
  ],
});

try {
  const context = await browser.newContext({ acceptDownloads: true, viewport: { width: 1400, height: 1000 } });
  const page = await context.newPage();
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));

  // Saves what the link at `selector` downloads. The click is dispatched on
  // the anchor itself, so no hit-testing against a page that re-renders
  // every 2 s is involved; a download that does not start is retried (and
  // reported), since headless chromium now and then drops one.
  async function download(selector) {
    for (let attempt = 1; ; attempt++) {
      try {
        const [dl] = await Promise.all([
          page.waitForEvent("download", { timeout: 10000 }),
          page.locator(selector).dispatchEvent("click"),
        ]);
        if (attempt > 1) console.log(`note: ${selector} downloaded at attempt ${attempt}`);
        return dl;
      } catch (e) {
        if (attempt === 3) throw e;
      }
    }
  }

  if (phase === "progress") {
    const workerToken = arg3;
    const runs = await json(`/api/runs?study=${study}`);
    await page.goto(`${base}/#/study/${study}`);
    await page.waitForSelector("td.run");
    const statuses = await page.$$eval("td.run", (tds) => tds.map((t) => t.dataset.status));
    check(statuses.length === runs.length, `the grid shows all ${runs.length} runs (${statuses.length})`);
    check(statuses.every((s) => s === "queued"), `every run is queued: ${statuses.join(",")}`);
    // A marker that a reload would wipe.
    await page.evaluate(() => (window.__notReloaded = true));
    const auth = { Authorization: `Bearer ${workerToken}`, "Content-Type": "application/json" };
    const claim = await json("/api/worker/claim", { method: "POST", headers: auth, body: JSON.stringify({ worker: "browser-test" }) });
    const cell = `td.run[data-run="${claim.run}"]`;
    await page.waitForSelector(`${cell}[data-status="running"]`, { timeout: 10000 });
    check(true, `run ${claim.run} shows as running once claimed`);
    for (const update of [1, 2]) {
      await json(`/api/worker/runs/${claim.run}/curve`, {
        method: "POST",
        headers: auth,
        body: JSON.stringify({ lease: claim.lease, rows: [{ update, env_steps: 32 * update, elapsed_s: update }] }),
      });
      await page.waitForFunction(
        ([sel, u]) => document.querySelector(sel)?.textContent.includes(`update ${u} of`),
        [cell, update],
        { timeout: 10000 },
      );
      check(true, `run ${claim.run} shows update ${update} without a reload`);
    }
    check(await page.evaluate(() => window.__notReloaded === true), "the page was never reloaded");
    // Hand the run back to the real workers.
    await json(`/api/worker/runs/${claim.run}/release`, { method: "POST", headers: auth, body: JSON.stringify({ lease: claim.lease }) });
  } else if (phase === "results") {
    const [exportDir, shotDir] = [arg3, arg4];
    await page.goto(`${base}/#/`);
    await page.waitForSelector("#studies tbody tr");
    await page.screenshot({ path: join(shotDir, "studies.png"), fullPage: true });
    const runs = await json(`/api/runs?study=${study}`);
    const labels = (await json(`/api/studies/${study}`)).condition_labels.map((l) => l[1]);
    await page.goto(`${base}/#/study/${study}`);
    await page.waitForSelector("#results figure[data-figure] svg", { timeout: 20000 });
    const statuses = await page.$$eval("td.run", (tds) => tds.map((t) => t.dataset.status));
    check(statuses.length === runs.length && statuses.every((s) => s === "succeeded"), `all ${runs.length} runs succeeded on the grid`);
    // Each figure: an <svg> naming its series.
    const expected = {
      cot_decomp: labels,
      gait_emergence: labels,
      tilt_sweep: ["W⁺/d", "(W⁺ + W⁻)/d", ...labels],
      joint_power_phase: ["Ankle pitch", "Knee", "Hip pitch", ...labels],
      joint_work_share: ["Ankle pitch", "Knee", "Hip pitch", "Human walking (reference)"],
      hardware_improvement: ["No AMP", "Forward"],
    };
    const figures = await json(`/api/studies/${study}/figures`);
    check(figures.length === Object.keys(expected).length, `${figures.length} figures offered`);
    for (const f of figures) {
      const texts = await page.$$eval(`figure[data-figure="${f.name}"] svg text`, (ts) => ts.map((t) => t.textContent));
      const shapes = await page.$$eval(`figure[data-figure="${f.name}"] svg :is(rect, polygon, polyline, path, circle)`, (s) => s.length);
      for (const want of expected[f.name]) {
        check(texts.some((t) => t.includes(want)), `figure ${f.name} shows series "${want}"`);
      }
      check(shapes > 5, `figure ${f.name} draws its series (${shapes} shapes)`);
      const dl = await download(`figure[data-figure="${f.name}"] figcaption a`);
      const saved = readFileSync(await dl.path(), "utf8");
      check(saved.startsWith("<svg") && dl.suggestedFilename().endsWith(`${f.name}.svg`), `figure ${f.name} downloads as ${dl.suggestedFilename()}`);
    }
    // Each table: rendered with one row per result, and downloads equal to `pdwlab export`.
    const tables = await json(`/api/studies/${study}/tables`);
    for (const t of tables) {
      const data = await json(`/api/studies/${study}/tables/${t.name}`);
      const rows = await page.$$eval(`section[data-table="${t.name}"] table tbody tr`, (trs) => trs.length);
      check(rows === data.rows.length, `table ${t.name} renders its ${data.rows.length} rows`);
      for (const [cls, ext] of [["csv", "csv"], ["latex", "latex"]]) {
        const dl = await download(`section[data-table="${t.name}"] a.${cls}`);
        const saved = readFileSync(await dl.path(), "utf8");
        const printed = readFileSync(join(exportDir, `${t.name}.${ext}`), "utf8");
        check(saved === printed, `table ${t.name}: the ${ext} download equals pdwlab export (${saved.length} bytes)`);
      }
    }
    // The imported hardware traversals, one row each.
    const traversals = await json(`/api/studies/${study}/traversals`);
    const listed = await page.$$eval("section[data-traversals] tbody tr", (trs) => trs.map((tr) => tr.children[2].textContent));
    check(traversals.length > 0 && listed.length === traversals.length && traversals.every((t) => listed.includes(t.name)), `the ${traversals.length} hardware traversals are listed`);
    // Two conditions' episodes side by side: the first and the last
    // condition of seed 1, the same trial; both play from the start.
    await page.waitForSelector("#study-compare .cmp-show");
    await page.locator("#study-compare .cmp-show").dispatchEvent("click");
    await page.waitForFunction(() => document.querySelectorAll("#study-compare .cmp-side .gait[data-frames]").length === 2, null, { timeout: 10000 });
    const sides = await page.$$eval("#study-compare .cmp-side", (ds) => ds.map((d) => [Number(d.dataset.run), d.querySelector(".gait").dataset.protocol, d.querySelector(".gait").dataset.speed]));
    const byId = Object.fromEntries(runs.map((r) => [r.id, r]));
    const [ra, rb] = sides.map(([id]) => byId[id]);
    check(ra.condition !== rb.condition && ra.seed === rb.seed && sides[0][1] === sides[1][1] && sides[0][2] === sides[1][2], `two conditions side by side, the same seed and trial (${ra.condition} and ${rb.condition}, seed ${ra.seed}, ${sides[0][1]} at ${sides[0][2]})`);
    await page.locator("#study-compare .cmp-play").dispatchEvent("click");
    await page.waitForFunction(() => [...document.querySelectorAll("#study-compare .cmp-side .gait")].every((g) => Number(g.dataset.frame) > 3), null, { timeout: 10000 });
    check(true, "both play from the start");
    await page.screenshot({ path: join(shotDir, "study.png"), fullPage: true });
    const run = runs[0].id;
    await page.goto(`${base}/#/run/${run}`);
    await page.waitForSelector("svg[data-series^='terms.']");
    const terms = await page.$$eval("svg[data-series^='terms.']", (s) => s.length);
    // 14 of r^base, 3 PDW terms and the two gait terms.
    check(terms === 19, `the run page plots each of the 19 reward terms (${terms})`);
    const protocols = await page.$$eval("table tbody tr td:first-child", (tds) => [...new Set(tds.map((t) => t.textContent))]);
    for (const p of ["fixed_speed", "forward_phase", "push_recovery"]) {
      check(protocols.includes(p), `the run page's evaluation has ${p} episodes (${protocols.join(", ")})`);
    }
    // The rerun recordings the run holds, one download link each (none in
    // this build's study: the feature is off in the default build).
    const recordings = await json(`/api/runs/${run}/recordings`);
    const links = await page.$$eval("#recordings a", (as) => as.map((a) => a.getAttribute("href")));
    check(
      links.length === recordings.length && recordings.every((r) => links.includes(`/api/runs/${run}/recording?protocol=${r.protocol}&speed=${r.speed}`)),
      `one download link per rerun recording (${recordings.length})`,
    );
    // The stride viewer: one per recorded episode; it plays, the slider
    // seeks, and the feet drawn in contact are the recorded ones.
    const gaits = await json(`/api/runs/${run}/gaits`);
    check(gaits.length > 0 && gaits.some((g) => g.protocol === "fixed_speed"), `the run holds pose traces (${gaits.map((g) => `${g.protocol}@${g.speed}`).join(", ")})`);
    const g = gaits.find((x) => x.protocol === "fixed_speed");
    const viewer = `.gait[data-protocol="fixed_speed"][data-speed="${g.speed}"]`;
    await page.waitForSelector(`${viewer}[data-frames]`, { timeout: 10000 });
    check((await page.$$(".gait")).length === gaits.length, `one viewer per trace (${gaits.length})`);
    const trace = await json(`/api/runs/${run}/gait?protocol=fixed_speed&speed=${g.speed}`);
    const frames = Number(await page.$eval(viewer, (v) => v.dataset.frames));
    check(frames === trace.frames.length && frames > 10, `the viewer holds the trace's ${trace.frames.length} frames`);
    const frameNow = async () => Number(await page.$eval(viewer, (v) => v.dataset.frame));
    const before = await frameNow();
    await page.locator(`${viewer} .gait-play`).dispatchEvent("click");
    await page.waitForFunction(([sel, f0]) => Number(document.querySelector(sel).dataset.frame) > f0 + 5, [viewer, before], { timeout: 10000 });
    check(true, `playing advances the animation (from frame ${before} to ${await frameNow()})`);
    await page.locator(`${viewer} .gait-play`).dispatchEvent("click");
    // Seek to the first touchdown (a foot's contact after a frame without it)
    // and to a frame of the other contact state: the marks follow the trace.
    let down = trace.frames.findIndex((f, i) => i > 0 && f.contact.some((c, j) => c && !trace.frames[i - 1].contact[j]));
    if (down < 0) down = Math.floor(frames / 2);
    for (const target of [down, Math.max(0, down - 1), frames - 1]) {
      await page.$eval(`${viewer} .gait-slider`, (s, v) => {
        s.value = String(v);
        s.dispatchEvent(new Event("input"));
      }, target);
      const [at, contact] = await page.$eval(viewer, (v) => [Number(v.dataset.frame), v.dataset.contact]);
      const want = trace.frames[target].contact.map((c) => (c ? 1 : 0)).join(",");
      check(at === target && contact === want, `the slider seeks to frame ${target}, feet in contact ${contact} as recorded (${want})`);
    }
    const bars = await page.$$eval(`${viewer} .gait-bar`, (b) => b.length);
    check(bars === trace.joints.length, `the stride's power is shown for each of the ${trace.joints.length} joints`);
    const painted = await page.$eval(`${viewer} canvas.gait-side`, (c) => {
      const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
      let n = 0;
      for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++;
      return n;
    });
    check(painted > 500, `the side view draws the robot (${painted} pixels painted)`);
    await page.screenshot({ path: join(shotDir, "run.png"), fullPage: true });
    check(true, "screenshots taken");
  } else {
    check(false, `unknown phase ${phase}`);
  }
  check(errors.length === 0, `no script errors on the page ${errors.join("; ")}`);
} finally {
  await browser.close();
}
