// pdwlab dashboard: studies, a study's condition × seed grid, a run's
// curves and evaluation. Hash routes (#/, #/study/ID, #/run/ID); the view
// in sight is refreshed every 2 s without reloading the page.

const $ = (sel) => document.querySelector(sel);
const fmtTime = (t) => (t ? new Date(t * 1000).toLocaleString() : "");
const num = (x, d = 3) => (x === null || x === undefined || Number.isNaN(x) ? "" : Number(x).toFixed(d));

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}

async function api(path, opts = {}) {
  const r = await fetch(path, opts);
  const text = await r.text();
  let body = null;
  try {
    body = JSON.parse(text);
  } catch (_) {
    body = text;
  }
  if (!r.ok) throw new Error((body && body.error) || `${r.status}`);
  return body;
}

function token() {
  return localStorage.getItem("pdwlab-submit-token") || "";
}

async function act(runId, what) {
  try {
    await api(`/api/runs/${runId}/${what}`, {
      method: "POST",
      headers: { Authorization: `Bearer ${token()}` },
    });
    $("#message").textContent = `run ${runId}: ${what} done`;
  } catch (e) {
    $("#message").textContent = `run ${runId}: ${what} refused: ${e.message}`;
  }
  refresh();
}

function eta(r) {
  if (r.status !== "running" || !r.updates_done || !r.elapsed_s) return "";
  const left = ((r.updates_total - r.updates_done) * r.elapsed_s) / r.updates_done;
  return `${Math.round(left)} s`;
}

async function viewStudies(root) {
  const studies = await api("/api/studies");
  const rows = studies.map((s) => {
    const p = s.progress;
    const total = p.queued + p.running + p.succeeded + p.failed + p.cancelled;
    return el(
      "tr",
      { class: p.failed > 0 ? "failed" : "" },
      el("td", {}, s.id),
      el("td", {}, el("a", { href: `#/study/${s.id}` }, `${s.name}: ${s.title}`)),
      el("td", {}, s.scale),
      el("td", {}, total),
      el("td", {}, p.queued),
      el("td", {}, p.running),
      el("td", {}, p.succeeded),
      el("td", {}, p.failed),
      el("td", {}, fmtTime(s.created_at)),
      el("td", {}, fmtTime(s.finished_at)),
    );
  });
  root.replaceChildren(
    el("h2", {}, "Studies"),
    el(
      "table",
      { id: "studies" },
      el("thead", {}, el("tr", {}, ...["ID", "Study", "Scale", "Runs", "Queued", "Running", "Succeeded", "Failed", "Submitted", "Finished"].map((h) => el("th", {}, h)))),
      el("tbody", {}, ...rows),
    ),
  );
}

async function viewStudy(root, id) {
  const [study, runs, tables] = await Promise.all([
    api(`/api/studies/${id}`),
    api(`/api/runs?study=${id}`),
    api(`/api/studies/${id}/tables`),
  ]);
  const seeds = study.seeds;
  const cell = (cond, seed) => {
    const r = runs.find((x) => x.condition === cond && x.seed === seed);
    if (!r) return el("td", {}, "");
    const buttons = [];
    if (r.status === "queued" || r.status === "running") buttons.push(el("button", { onclick: () => act(r.id, "cancel") }, "cancel"));
    if (r.status === "failed" || r.status === "cancelled") buttons.push(el("button", { onclick: () => act(r.id, "retry") }, "retry"));
    return el(
      "td",
      { class: `run ${r.status}`, "data-run": r.id, "data-status": r.status },
      el("a", { href: `#/run/${r.id}` }, r.status),
      el("div", { class: "progress" }, `update ${r.updates_done} of ${r.updates_total}`),
      el("div", { class: "small" }, `${r.env_steps} steps, ${num(r.elapsed_s, 0)} s${eta(r) ? ", ETA " + eta(r) : ""}`),
      el("div", { class: "small" }, `attempts ${r.attempts}/${r.max_attempts}`),
      r.error ? el("div", { class: "error" }, r.error) : "",
      ...buttons,
    );
  };
  const grid = el(
    "table",
    { id: "grid" },
    el("thead", {}, el("tr", {}, el("th", {}, "Condition"), ...seeds.map((s) => el("th", {}, `seed ${s}`)))),
    el(
      "tbody",
      {},
      ...study.condition_labels.map(([cond, label]) => el("tr", {}, el("th", {}, label), ...seeds.map((s) => cell(cond, s)))),
    ),
  );
  const head = [el("h2", {}, `Study ${study.id}: ${study.name} (${study.scale})`), el("p", {}, study.title), grid];
  const res = await results(study, runs, tables);
  // Only what changed is replaced: the results stay in the page (and a
  // download link under the pointer stays attached) between refreshes.
  if (root.dataset.view !== `study:${study.id}`) {
    root.dataset.view = `study:${study.id}`;
    root.replaceChildren(el("div", { id: "study-head" }), el("div", { id: "study-results" }));
  }
  root.querySelector("#study-head").replaceChildren(...head);
  const holder = root.querySelector("#study-results");
  if (holder.firstChild !== res) holder.replaceChildren(res);
  const cmp = root.querySelector("#study-compare") || root.appendChild(el("div", { id: "study-compare" }));
  if (runs.some((r) => r.status === "succeeded") && !cmp.firstChild) cmp.replaceChildren(compareGaits(study, runs));
}

// Two conditions' recorded episodes side by side, for one seed: each run
// evaluates with episodes drawn from its seed, so environment 0's first
// episode of a protocol is the same trial (initial state, commands, pushes)
// for every condition of that seed. Built once per study page and kept, so
// that the 2 s refresh does not restart the animations.
function compareGaits(study, runs) {
  const conds = study.condition_labels;
  const pick = (cls, choose) =>
    el("select", { class: cls }, ...conds.map(([c, l], i) => el("option", i === choose ? { value: c, selected: "" } : { value: c }, l)));
  const a = pick("cmp-a", 0);
  const b = pick("cmp-b", conds.length - 1);
  const seed = el("select", { class: "cmp-seed" }, ...study.seeds.map((x) => el("option", { value: x }, `seed ${x}`)));
  const trial = el("select", { class: "cmp-trial" }, el("option", { value: "fixed_speed|1" }, "fixed_speed, 1 m/s"));
  const out = el("div", { class: "cmp-views" });
  const show = el("button", { class: "cmp-show" }, "show side by side");
  const both = el("button", { class: "cmp-play" }, "play both from the start");
  show.addEventListener("click", async () => {
    const run = (c) => runs.find((r) => r.condition === c && String(r.seed) === seed.value);
    const [ra, rb] = [run(a.value), run(b.value)];
    if (!ra || !rb) return out.replaceChildren(el("p", {}, "no such run"));
    const [ga, gb] = await Promise.all([api(`/api/runs/${ra.id}/gaits`), api(`/api/runs/${rb.id}/gaits`)]);
    const key = (g) => `${g.protocol}|${g.speed}`;
    const common = ga.filter((g) => gb.some((h) => key(h) === key(g)));
    if (!common.length) return out.replaceChildren(el("p", {}, "the two runs have no recorded episode of the same protocol"));
    const chosen = common.find((g) => key(g) === trial.value) || common[0];
    trial.replaceChildren(...common.map((g) => el("option", key(g) === key(chosen) ? { value: key(g), selected: "" } : { value: key(g) }, `${g.protocol}, ${Number(g.speed) ? g.speed + " m/s" : "drawn"}`)));
    const label = (c) => (conds.find(([x]) => x === c) || [c, c])[1];
    const side = (r, gs) =>
      el("div", { class: "cmp-side", "data-run": r.id }, el("h4", {}, `${label(r.condition)}, seed ${r.seed}`), gaitViewer(r.id, gs.find((g) => key(g) === key(chosen)), false));
    out.replaceChildren(side(ra, ga), side(rb, gb));
  });
  both.addEventListener("click", () => {
    for (const v of out.querySelectorAll(".gait")) {
      const slider = v.querySelector(".gait-slider");
      slider.value = "0";
      slider.dispatchEvent(new Event("input"));
      const play = v.querySelector(".gait-play");
      if (play.textContent === "play") play.click();
    }
  });
  return el("div", {}, el("h3", {}, "Gaits side by side"), el("div", { class: "gait-controls" }, a, b, seed, trial, show, both), out);
}

// LaTeX headings (`$v^*$ [m/s]`) as plain text.
const plainHeading = (h) =>
  h
    .replace(/\\bar\s*v/g, "v̄")
    .replace(/\\(mathrm|textbf)/g, "")
    .replace(/\\theta/g, "θ")
    .replace(/\\circ/g, "°")
    .replace(/\\%/g, "%")
    .replace(/\\geq/g, "≥")
    .replace(/[$\\{}^]/g, "")
    .replace(/\s+/g, " ")
    .trim();

function cellText(c, col) {
  if (c === null || c === undefined) return "–";
  if (typeof c === "string") return c;
  if (typeof c === "number") return Number.isInteger(c) && col.digits === 0 ? String(c) : num(c, col.digits);
  if (typeof c === "object" && "mean" in c) return `${num(c.mean, col.digits)} ± ${num(c.sd, col.digits)}`;
  // A percentage change (signed) and a value with significance stars.
  if (typeof c === "object" && "percent" in c) return `${c.percent > 0 ? "+" : ""}${num(c.percent, 1)} %`;
  if (typeof c === "object" && "mark" in c) return `${cellText(c.value, col)}${c.mark}`;
  return String(c);
}

function renderTable(t) {
  return el(
    "table",
    { class: "result", "data-table": t.name },
    el("caption", {}, t.caption),
    el("thead", {}, el("tr", {}, ...t.columns.map((c) => el("th", {}, plainHeading(c.heading) || c.key)))),
    el("tbody", {}, ...t.rows.map((row) => el("tr", {}, ...row.map((c, i) => el("td", {}, cellText(c, t.columns[i])))))),
  );
}

// Figures and tables only change when a run finishes: they are fetched
// again only then, and the same nodes are shown between refreshes. The
// promise is kept, so a refresh that starts while they load waits for the
// same nodes instead of building others.
let resultsCache = { key: null, promise: null };

function results(study, runs, tables) {
  const done = runs.filter((r) => r.status === "succeeded").map((r) => r.id).join(",");
  const key = `${study.id}:${done}`;
  if (resultsCache.key !== key) {
    const promise = buildResults(study, tables);
    resultsCache = { key, promise };
    // A failed load is retried at the next refresh.
    promise.catch(() => {
      if (resultsCache.promise === promise) resultsCache = { key: null, promise: null };
    });
  }
  return resultsCache.promise;
}

async function buildResults(study, tables) {
  const figures = await api(`/api/studies/${study.id}/figures`);
  const figNodes = await Promise.all(
    figures.map(async (f) => {
      const svg = await fetch(f.svg).then((r) => r.text());
      const holder = el("div", { class: "svg" });
      // The SVG is drawn by our own server from stored numbers.
      holder.innerHTML = svg;
      return el(
        "figure",
        { "data-figure": f.name },
        holder,
        el("figcaption", {}, `${f.description} `, el("a", { href: `${f.svg}?download=1`, download: `${study.name}_${f.name}.svg` }, "SVG")),
      );
    }),
  );
  const tableNodes = await Promise.all(
    tables.map(async (t) => {
      const data = await api(`/api/studies/${study.id}/tables/${t.name}`);
      return el(
        "section",
        { class: "table", "data-table": t.name },
        el("h4", {}, t.name, " ", el("a", { href: t.csv, download: `${data.name}.csv`, class: "csv" }, "CSV"), " ", el("a", { href: t.latex, download: `${data.name}.tex`, class: "latex" }, "LaTeX")),
        el("p", { class: "small" }, t.description),
        renderTable(data),
      );
    }),
  );
  // Hardware traversals imported with the study (`pdwlab hardware import`).
  const traversals = await api(`/api/studies/${study.id}/traversals`);
  const fmt = (x, d) => (x === null || x === undefined ? "–" : num(x, d));
  const hardware = traversals.length
    ? [
        el("h3", {}, "Hardware traversals"),
        el(
          "section",
          { class: "traversals", "data-traversals": String(traversals.length) },
          el(
            "table",
            { class: "result" },
            el("thead", {}, el("tr", {}, ...["Condition", "Direction", "Log", "Distance [m]", "Speed [m/s]", "CoT", "CoT⁺", "Contact"].map((h) => el("th", {}, h)))),
            el(
              "tbody",
              {},
              ...traversals.map((t) =>
                el(
                  "tr",
                  {},
                  el("td", {}, t.condition),
                  el("td", {}, t.direction),
                  el("td", {}, t.name),
                  el("td", {}, fmt(t.recovery.distance, 2)),
                  el("td", {}, fmt(t.recovery.speed, 3)),
                  el("td", {}, fmt(t.recovery.cot, 3)),
                  el("td", {}, fmt(t.recovery.cot_pos, 3)),
                  el("td", {}, t.recovery.logged_contact ? "logged" : "from foot height"),
                ),
              ),
            ),
          ),
        ),
      ]
    : [];
  return el("div", { id: "results" }, el("h3", {}, "Results"), el("div", { class: "figures" }, ...figNodes), el("h3", {}, "Tables"), ...tableNodes, ...hardware);
}

// A line plot of one logged quantity against the update index; `key` is a
// field of the update's row, or `terms.NAME` for one reward term.
function plot(curve, key, label) {
  const get = (r) => (key.startsWith("terms.") ? (r.terms || {})[key.slice(6)] : r[key]);
  const pts = curve.filter((r) => typeof get(r) === "number").map((r) => [r.update, get(r)]);
  const w = 320;
  const h = 120;
  const svg = document.createElementNS("http://www.w3.org/2000/svg", "svg");
  svg.setAttribute("width", w);
  svg.setAttribute("height", h);
  svg.setAttribute("data-series", key);
  if (pts.length > 0) {
    const xs = pts.map((p) => p[0]);
    const ys = pts.map((p) => p[1]);
    const [x0, x1] = [Math.min(...xs), Math.max(...xs)];
    let [y0, y1] = [Math.min(...ys), Math.max(...ys)];
    if (y0 === y1) [y0, y1] = [y0 - 1, y1 + 1];
    const sx = (x) => 5 + ((x - x0) / Math.max(1, x1 - x0)) * (w - 10);
    const sy = (y) => h - 15 - ((y - y0) / (y1 - y0)) * (h - 30);
    const line = document.createElementNS("http://www.w3.org/2000/svg", "polyline");
    line.setAttribute("points", pts.map(([x, y]) => `${sx(x)},${sy(y)}`).join(" "));
    line.setAttribute("fill", "none");
    line.setAttribute("stroke", "#246");
    svg.append(line);
    const t = document.createElementNS("http://www.w3.org/2000/svg", "text");
    t.setAttribute("x", 5);
    t.setAttribute("y", h - 2);
    t.setAttribute("font-size", "10");
    t.textContent = `${label}: ${num(ys[ys.length - 1])} (range ${num(y0)}–${num(y1)})`;
    svg.append(t);
  }
  return el("figure", {}, svg);
}

// The stride viewer: one recorded evaluation episode (GET
// /api/runs/ID/gait, a locomotion::gait::GaitTrace) drawn as a side view
// (x–z: the stick figure of the robot's points, joint to joint) and, for
// runs with omnidirectional commands, a top view (x–y); play/pause, speed, a
// time slider, the feet in contact filled, the ground tilted by the trace's
// gravity tilt, and the per-joint power over the current stride. A viewer
// node is kept per (run, protocol, speed), so that the page's 2 s refresh
// moves it instead of restarting it.
const gaitViewers = new Map();

function gaitViewer(runId, info, omni) {
  const key = `${runId}|${info.protocol}|${info.speed}`;
  if (gaitViewers.has(key)) return gaitViewers.get(key);
  const W = 480;
  const side = el("canvas", { width: W, height: 220, class: "gait-side" });
  const top = el("canvas", { width: W, height: 160, class: "gait-top" });
  top.hidden = !omni;
  const slider = el("input", { type: "range", min: 0, max: 0, value: 0, step: 1, class: "gait-slider" });
  const play = el("button", { class: "gait-play" }, "play");
  const rate = el("select", { class: "gait-rate" }, ...[0.25, 0.5, 1, 2].map((v) => el("option", v === 1 ? { value: v, selected: "" } : { value: v }, `${v}×`)));
  const clock = el("span", { class: "gait-time" }, "loading…");
  const power = el("div", { class: "gait-power" });
  const speed = Number(info.speed) ? `${info.speed} m/s` : "drawn commands";
  const node = el(
    "div",
    { class: "gait", "data-protocol": info.protocol, "data-speed": info.speed, "data-frame": "0" },
    el("h4", {}, `${info.protocol}, ${speed}: first episode, ${info.frames} control steps${info.fell ? ", fell" : ""}`),
    el("div", { class: "gait-views" }, el("div", {}, side, top), power),
    el("div", { class: "gait-controls" }, play, rate, slider, clock),
  );
  gaitViewers.set(key, node);
  const st = { trace: null, frame: 0, playing: false, last: null, carry: 0 };
  const leftOf = (name) => /left/i.test(name);
  const rightOf = (name) => /right/i.test(name);

  // The stride holding frame i: from the left foot's touchdown at or before
  // it to its next touchdown (the whole episode without touchdowns).
  function stride(i) {
    const f = st.trace.frames;
    const down = (k) => k > 0 && f[k].contact[0] && !f[k - 1].contact[0];
    let a = i;
    while (a > 0 && !down(a)) a--;
    let b = i + 1;
    while (b < f.length - 1 && !down(b)) b++;
    return [a, b];
  }

  function drawView(canvas, frame, axes) {
    const t = st.trace;
    const ctx = canvas.getContext("2d");
    const [w, h] = [canvas.width, canvas.height];
    ctx.clearRect(0, 0, w, h);
    const root = frame.pos[0];
    // Three metres across, centred on the root, in both views.
    const span = 3.0;
    const k = w / span;
    const cx = w / 2;
    const groundY = axes === "xz" ? h - 30 : h / 2;
    const X = (p) => cx + (p[0] - root[0]) * k;
    const Y = (p) => (axes === "xz" ? groundY - p[2] * k : groundY - (p[1] - root[1]) * k);
    if (axes === "xz") {
      // The ground, tilted by the gravity field's angle, and metre ticks.
      const tilt = ((t.tilt_deg || 0) * Math.PI) / 180;
      ctx.strokeStyle = "#888";
      ctx.beginPath();
      ctx.moveTo(0, groundY + cx * Math.tan(tilt));
      ctx.lineTo(w, groundY - cx * Math.tan(tilt));
      ctx.stroke();
      for (let m = Math.floor(root[0] - span / 2); m <= root[0] + span / 2; m++) {
        ctx.fillStyle = "#888";
        ctx.fillText(`${m} m`, X([m, 0, 0]) + 2, groundY + 12);
        ctx.fillRect(X([m, 0, 0]), groundY, 1, 4);
      }
    }
    t.parents.forEach((p, b) => {
      if (p === null || p === undefined) return;
      const name = t.points[b];
      ctx.strokeStyle = leftOf(name) ? "#2a6fdb" : rightOf(name) ? "#d9534f" : "#333";
      ctx.lineWidth = 3;
      ctx.beginPath();
      ctx.moveTo(X(frame.pos[p]), Y(frame.pos[p]));
      ctx.lineTo(X(frame.pos[b]), Y(frame.pos[b]));
      ctx.stroke();
    });
    t.feet.forEach((b, j) => {
      const p = frame.pos[b];
      ctx.beginPath();
      ctx.arc(X(p), Y(p), 5, 0, 2 * Math.PI);
      ctx.strokeStyle = j === 0 ? "#2a6fdb" : "#d9534f";
      ctx.lineWidth = 2;
      ctx.stroke();
      if (frame.contact[j]) {
        ctx.fillStyle = ctx.strokeStyle;
        ctx.fill();
      }
    });
  }

  function drawPower(i) {
    const t = st.trace;
    const [a, b] = stride(i);
    const n = Math.max(1, b - a);
    const pos = t.joints.map(() => 0);
    const neg = t.joints.map(() => 0);
    for (let k = a; k < b; k++) {
      t.frames[k].power.forEach((p, j) => {
        if (p > 0) pos[j] += p / n;
        else neg[j] -= p / n;
      });
    }
    const most = Math.max(1, ...pos, ...neg);
    const rows = t.joints.map((name, j) =>
      el(
        "div",
        { class: "gait-bar" },
        el("span", { class: "gait-joint" }, name.replace(/_joint$/, "")),
        el("span", { class: "gait-neg", style: `width:${(60 * neg[j]) / most}px`, title: `${num(neg[j], 1)} W` }),
        el("span", { class: "gait-pos", style: `width:${(60 * pos[j]) / most}px`, title: `${num(pos[j], 1)} W` }),
        el("span", {}, `+${num(pos[j], 0)} / −${num(neg[j], 0)} W`),
      ),
    );
    power.replaceChildren(el("div", { class: "gait-stride" }, `mean joint power, stride ${num(a * t.dt, 2)}–${num(b * t.dt, 2)} s (positive | negative)`), ...rows);
  }

  function show(i) {
    const t = st.trace;
    st.frame = Math.max(0, Math.min(t.frames.length - 1, i));
    const f = t.frames[st.frame];
    drawView(side, f, "xz");
    if (!top.hidden) drawView(top, f, "xy");
    slider.value = st.frame;
    node.dataset.frame = String(st.frame);
    node.dataset.contact = f.contact.map((c) => (c ? 1 : 0)).join(",");
    clock.textContent = `t = ${num(f.t, 2)} s, v* = ${num(f.command[0], 2)} m/s, v = ${num(f.velocity[0], 2)} m/s`;
    drawPower(st.frame);
  }

  function tick(now) {
    if (!node.isConnected && st.last !== null) {
      // Off the page (another view): stop, so that nothing runs unseen.
      st.playing = false;
      play.textContent = "play";
    }
    if (st.playing) {
      if (st.last !== null) {
        st.carry += ((now - st.last) / 1000) * Number(rate.value) / st.trace.dt;
        const step = Math.floor(st.carry);
        st.carry -= step;
        if (step > 0) show(st.frame + step >= st.trace.frames.length ? 0 : st.frame + step);
      }
      st.last = now;
      requestAnimationFrame(tick);
    } else {
      st.last = null;
    }
  }

  play.addEventListener("click", () => {
    if (!st.trace) return;
    st.playing = !st.playing;
    play.textContent = st.playing ? "pause" : "play";
    if (st.playing) requestAnimationFrame(tick);
  });
  slider.addEventListener("input", () => st.trace && show(Number(slider.value)));
  api(`/api/runs/${runId}/gait?protocol=${encodeURIComponent(info.protocol)}&speed=${info.speed}`)
    .then((trace) => {
      st.trace = trace;
      slider.max = trace.frames.length - 1;
      node.dataset.frames = String(trace.frames.length);
      show(0);
    })
    .catch((e) => {
      clock.textContent = `trace not loaded: ${e.message}`;
    });
  return node;
}

async function viewRun(root, id) {
  const [run, curve, episodes, gaits, recordings] = await Promise.all([
    api(`/api/runs/${id}`),
    api(`/api/runs/${id}/curve`),
    api(`/api/runs/${id}/episodes`),
    api(`/api/runs/${id}/gaits`),
    api(`/api/runs/${id}/recordings`),
  ]);
  const omni = episodes.some((e) => e.protocol === "omni_random");
  // One row per protocol and commanded speed.
  const groups = new Map();
  for (const e of episodes) {
    const key = `${e.protocol}|${e.speed}`;
    if (!groups.has(key)) groups.set(key, []);
    groups.get(key).push(e.record);
  }
  const mean = (xs) => (xs.length ? xs.reduce((a, b) => a + b, 0) / xs.length : null);
  const evalRows = [...groups.entries()].map(([key, recs]) => {
    const [protocol, speed] = key.split("|");
    const pick = (k) => recs.map((r) => r[k]).filter((v) => typeof v === "number");
    return el(
      "tr",
      {},
      el("td", {}, protocol),
      el("td", {}, Number(speed) ? speed : "drawn"),
      el("td", {}, recs.length),
      el("td", {}, num(mean(recs.map((r) => (r.terminated ? 0 : 1))), 2)),
      el("td", {}, num(mean(pick("tracking_error")))),
      el("td", {}, num(mean(pick("mean_speed")))),
      el("td", {}, num(mean(pick("cot")))),
      el("td", {}, num(mean(pick("cot_pos")))),
      el("td", {}, num(mean(pick("cot_neg")))),
      el("td", {}, num(mean(pick("gait_symmetry")), 2)),
      el("td", {}, recs.filter((r) => r.phase && Object.keys(r.phase).length).length),
    );
  });
  const terms = Object.keys((curve.find((r) => r.terms) || {}).terms || {});
  root.replaceChildren(
    el("h2", {}, `Run ${run.id}: ${run.condition}, seed ${run.seed} (${run.scale})`),
    el(
      "p",
      { id: "run-progress" },
      `${run.status}: update ${run.updates_done} of ${run.updates_total}, ${run.env_steps} env steps, ${num(run.elapsed_s, 0)} s, attempts ${run.attempts}, checkpoint ${run.checkpoint_update ?? "none"}`,
    ),
    run.error ? el("p", { class: "error" }, run.error) : "",
    el("p", {}, el("a", { href: `#/study/${run.study}` }, "back to the study")),
    el("h3", {}, "Training"),
    el(
      "div",
      { class: "plots" },
      plot(curve, "mean_reward", "reward / step"),
      plot(curve, "episode_length", "episode length"),
      plot(curve, "sigma", "σ(k)"),
      plot(curve, "theta_deg", "θ(k) [deg]"),
      plot(curve, "step_events", "step events / episode"),
      plot(curve, "fraction_five_steps", "fraction ≥ 5 steps"),
    ),
    el("h4", {}, "Reward terms (weighted, per step)"),
    el("div", { class: "plots" }, ...terms.map((t) => plot(curve, `terms.${t}`, t))),
    el("h3", {}, "Evaluation"),
    el(
      "table",
      {},
      el("thead", {}, el("tr", {}, ...["Protocol", "v* [m/s]", "Episodes", "Survival", "|v − v*|", "Speed", "CoT", "CoT+", "CoT−", "Symmetry", "Episodes with strides"].map((h) => el("th", {}, h)))),
      el("tbody", {}, ...evalRows),
    ),
    el("h3", {}, "Gait"),
    gaits.length
      ? el("div", { id: "gaits" }, ...gaits.map((g) => gaitViewer(id, g, omni)))
      : el("p", {}, "No recorded episodes (the scale key gait_trace is off, or the run is not evaluated yet)."),
    el("h3", {}, "Rerun recordings"),
    recordings.length
      ? el("p", {}, "Each protocol's first episode in full (bodies, contact forces, velocities, reward terms, joint power, running CoT); open a file with rerun FILE.rrd.")
      : "",
    recordings.length
      ? el(
          "ul",
          { id: "recordings" },
          ...recordings.map((r) =>
            el(
              "li",
              {},
              el(
                "a",
                {
                  href: `/api/runs/${id}/recording?protocol=${encodeURIComponent(r.protocol)}&speed=${r.speed}`,
                  download: `run-${id}-${r.protocol}-${r.speed}.rrd`,
                  "data-protocol": r.protocol,
                  "data-speed": r.speed,
                },
                `${r.protocol}${Number(r.speed) ? ` at ${r.speed} m/s` : ""}`,
              ),
              ` (${num(r.bytes / 1e6, 1)} MB)`,
            ),
          ),
        )
      : el("p", {}, "None (the scale key rerun_recording is off, or the run is not evaluated yet)."),
  );
}

// One refresh at a time: a slow one is not overtaken by the next tick; a
// request that arrives meanwhile (a hash change) runs right after it.
let refreshing = false;
let again = false;

async function refresh() {
  if (refreshing) {
    again = true;
    return;
  }
  refreshing = true;
  const root = $("#view");
  try {
    const h = await api("/api/health");
    $("#health").textContent = h.status;
    const [, kind, id] = (location.hash || "#/").split("/");
    if (kind !== "study") root.dataset.view = "";
    if (kind === "study") await viewStudy(root, id);
    else if (kind === "run") await viewRun(root, id);
    else await viewStudies(root);
  } catch (e) {
    $("#health").textContent = `error: ${e.message}`;
  } finally {
    refreshing = false;
    if (again) {
      again = false;
      refresh();
    }
  }
}

$("#token").value = token();
$("#token").addEventListener("change", (e) => localStorage.setItem("pdwlab-submit-token", e.target.value.trim()));
window.addEventListener("hashchange", refresh);
refresh();
setInterval(refresh, 2000);
