let IDS = [];  // from ?ids=1,2,3 or ?sweep=ID, read with the key
const fmt = (v, d = 3) => v == null ? "-" : Number(v).toFixed(d);
const COLORS = ["#06c", "#3a7", "#a60", "#b00", "#708", "#888"];
let runs = [];  // [{experiment, rows}]

// Runs grouped by (task, arm): runs of two tasks are never pooled. Each group is keyed by
// its label, the arm alone where every run has one task.
function arms() {
  const tasks = new Set(runs.map((r) => r.experiment.task));
  const out = new Map();
  for (const run of runs) {
    const { task, arm } = run.experiment;
    const label = tasks.size > 1 ? `${task} · ${arm}` : arm;
    if (!out.has(label)) out.set(label, []);
    out.get(label).push(run);
  }
  return out;
}

// A run's name in a group: its seed and, where two runs share it, its id too.
function runLabel(run, members) {
  const seed = run.experiment.seed;
  const shared = members.filter((m) => m.experiment.seed === seed).length > 1;
  return shared ? `s${seed} (#${run.experiment.id})` : `s${seed}`;
}

function drawCurves() {
  const metric = $("#metric").value, axis = $("#axis").value, svg = $("#curves");
  const W = +svg.getAttribute("width"), H = +svg.getAttribute("height"), L = 50, B = 30;
  const groups = [...arms()].map(([arm, members]) => {
    const byX = new Map();
    for (const { rows } of members) for (const r of rows) {
      if (r[metric] == null) continue;
      if (!byX.has(r[axis])) byX.set(r[axis], []);
      byX.get(r[axis]).push(r[metric]);
    }
    const points = [...byX].sort((a, b) => a[0] - b[0]).map(([x, v]) =>
      [x, v.reduce((a, b) => a + b, 0) / v.length, Math.min(...v), Math.max(...v)]);
    return { arm, n: members.filter((m) => m.rows.some((r) => r[metric] != null)).length, points };
  });
  const all = groups.flatMap((g) => g.points);
  const rate = metric.includes("success");  // success rates on their whole scale, 0 to 1
  const x1 = Math.max(1, ...all.map((p) => p[0]));
  const y1 = rate ? 1 : Math.max(1e-12, ...all.map((p) => p[3]));
  const y0 = Math.min(0, ...all.map((p) => p[2]));
  const X = (x) => L + (W - L - 10) * x / x1, Y = (y) => H - B - (H - B - 10) * (y - y0) / (y1 - y0 || 1);
  let out = `<line x1="${L}" y1="${H - B}" x2="${W - 10}" y2="${H - B}" stroke="#999"/>
    <line x1="${L}" y1="10" x2="${L}" y2="${H - B}" stroke="#999"/>
    <text x="${L - 4}" y="14" text-anchor="end" font-size="10">${fmt(y1)}</text>
    <text x="${L - 4}" y="${H - B}" text-anchor="end" font-size="10">${fmt(y0)}</text>
    <text x="${W - 10}" y="${H - 8}" text-anchor="end" font-size="10">${axis} ${x1}</text>`;
  groups.forEach((g, i) => {
    const c = COLORS[i % COLORS.length];
    const band = g.points.map((p) => `${X(p[0])},${Y(p[3])}`).concat(
      g.points.slice().reverse().map((p) => `${X(p[0])},${Y(p[2])}`)).join(" ");
    out += `<polygon class="band" points="${band}" fill="${c}" fill-opacity="0.15" stroke="none"/>`;
    out += `<polyline class="mean" data-arm="${esc(g.arm)}" fill="none" stroke="${c}" stroke-width="2"
      points="${g.points.map((p) => `${X(p[0])},${Y(p[1])}`).join(" ")}"/>`;
    out += `<text class="legend" x="${L + 8}" y="${24 + 14 * i}" font-size="11" fill="${c}">${esc(g.arm)} (n=${g.n})</text>`;
  });
  svg.innerHTML = out;
}

function drawAtEpoch() {
  const metric = $("#metric").value, epoch = +$("#epoch").value;
  $("#at-epoch tbody").innerHTML = [...arms()].map(([arm, members]) => {
    const values = members.map((m) => [runLabel(m, members), (m.rows.find((r) => r.epoch === epoch) || {})[metric]]);
    const known = values.map((v) => v[1]).filter((v) => v != null);
    const mean = known.length ? known.reduce((a, b) => a + b, 0) / known.length : null;
    const sd = known.length > 1 ? Math.sqrt(known.reduce((a, v) => a + (v - mean) ** 2, 0) / (known.length - 1)) : null;
    const perSeed = values.map(([label, v]) => `${label}: ${fmt(v)}`).join(", ");
    return `<tr data-arm="${esc(arm)}"><td>${esc(arm)}</td><td class="n">${known.length} of ${members.length}</td>
      <td class="mean">${fmt(mean)}</td><td>${fmt(sd)}</td><td>${perSeed}</td></tr>`;
  }).join("");
}

function drawSpecDiff() {
  const specs = runs.map((r) => r.experiment.spec);
  const fields = Object.keys(specs[0] || {}).filter((k) =>
    new Set(specs.map((s) => JSON.stringify(s[k]))).size > 1);
  $("#spec-diff thead").innerHTML = `<tr><th>experiment</th>${fields.map((f) => `<th>${esc(f)}</th>`).join("")}</tr>`;
  $("#spec-diff tbody").innerHTML = runs.map((r) => `<tr><td><a href="${r.experiment.links.page}">${r.experiment.id}</a></td>
    ${fields.map((f) => `<td>${esc(JSON.stringify(r.experiment.spec[f]))}</td>`).join("")}</tr>`).join("");
}

// The members named by the query: ?sweep=ID (every run of the sweep) or ?ids=1,2,3; null,
// with the reason shown, where the query names nothing that can be compared.
async function wanted() {
  const params = new URLSearchParams(location.search);
  const say = (message) => { $("#title").textContent = message; return null; };
  if (params.get("sweep")) {
    const sweep = params.get("sweep");
    const response = await fetch(`/sweeps/${encodeURIComponent(sweep)}`);
    if (!response.ok) return say(`No sweep ${sweep}`);
    return (await response.json()).experiments.map((e) => e.id);
  }
  const ids = [...new Set((params.get("ids") || "").split(",").filter(Boolean))];
  if (!ids.length) return say("No experiments: give ?ids=1,2,3 or ?sweep=ID");
  const found = await Promise.all(ids.map(async (id) =>
    (await fetch(`/experiments/${encodeURIComponent(id)}`)).ok));
  const missing = ids.filter((_, i) => !found[i]);
  return missing.length ? say(`No experiments ${missing.join(", ")}`) : ids.map(Number).sort((a, b) => a - b);
}

async function load() {
  IDS = await wanted();
  if (IDS === null) return;
  runs = await Promise.all(IDS.map(async (id) => ({
    experiment: await (await fetch(`/experiments/${id}`)).json(),
    rows: await (await fetch(`/experiments/${id}/metrics`)).json(),
  })));
  $("#count").textContent = runs.length;
  const last = Math.max(0, ...runs.flatMap((r) => r.rows.map((row) => row.epoch)));
  $("#epoch").max = last; $("#epoch").value = last;
  drawCurves(); drawAtEpoch(); drawSpecDiff();
  const report = await fetch(`/reports?ids=${IDS.join(",")}&format=html`);
  const page = new DOMParser().parseFromString(await report.text(), "text/html");
  $("#report").innerHTML = page.body.innerHTML;
}
$("#metric").addEventListener("change", () => { drawCurves(); drawAtEpoch(); });
$("#axis").addEventListener("change", drawCurves);
$("#epoch").addEventListener("input", drawAtEpoch);
load();
