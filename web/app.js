// The studies list, refreshed every 2 s without reloading the page.
const fmt = (t) => (t ? new Date(t * 1000).toLocaleString() : "");

async function refresh() {
  try {
    const h = await (await fetch("/api/health")).json();
    document.getElementById("health").textContent = h.status;
    const studies = await (await fetch("/api/studies")).json();
    const body = document.querySelector("#studies tbody");
    body.replaceChildren(
      ...studies.map((s) => {
        const tr = document.createElement("tr");
        const p = s.progress;
        const total = p.queued + p.running + p.succeeded + p.failed + p.cancelled;
        const cells = [s.id, `${s.name}: ${s.title}`, s.scale, total, p.queued, p.running, p.succeeded, p.failed, fmt(s.created_at), fmt(s.finished_at)];
        for (const c of cells) {
          const td = document.createElement("td");
          td.textContent = c;
          tr.appendChild(td);
        }
        if (p.failed > 0) tr.classList.add("failed");
        const td = document.createElement("td");
        for (const [name, fmtName] of [["summary", "csv"], ["summary", "latex"]]) {
          const a = document.createElement("a");
          a.href = `/api/studies/${s.id}/tables/${name}?format=${fmtName}`;
          a.textContent = `${name}.${fmtName === "csv" ? "csv" : "tex"} `;
          td.appendChild(a);
        }
        tr.appendChild(td);
        return tr;
      }),
    );
  } catch (e) {
    document.getElementById("health").textContent = "server unreachable";
  }
}
refresh();
setInterval(refresh, 2000);
