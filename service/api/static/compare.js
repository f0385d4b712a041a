let IDS = [];  // from ?ids=1,2,3 or ?sweep=ID, read with the key
const fmt = (v, d = 3) => v == null ? "-" : Number(v).toFixed(d);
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

function meanSd(values) {
  const mean = values.reduce((a, b) => a + b, 0) / values.length;
  const sd = values.length > 1
    ? Math.sqrt(values.reduce((a, v) => a + (v - mean) ** 2, 0) / (values.length - 1)) : null;
  return {mean, sd};
}

function drawCurves() {
  const metric = $("#metric").value, axis = $("#axis").value, how = $("#aggregate").value;
  const weight = smoothingWeight($("#smooth"));
  const groups = [...arms()].map(([arm, members]) => ({
    arm,
    n: members.filter((m) => m.rows.some((r) => r[metric] != null)).length,
    points: aggregated(members.map((m) => m.rows), metric, axis, weight, how),
  }));
  // A group whose curve is another's, point for point, would hide under it: say so.
  const key = (g) => JSON.stringify(g.points.map((p) => [p.x, p.center]));
  const lines = groups.map((g, i) => {
    const twin = groups.slice(0, i).find((h) => key(h) === key(g));
    const banded = g.points.some((p) => p.low != null);
    return {
      name: `${g.arm} (n=${g.n})` + (twin ? ` = ${twin.arm}, drawn dotted` : ""),
      x: g.points.map((p) => p.x), y: g.points.map((p) => p.center), dash: twin ? "dot" : "solid",
      // A twin's band is its twin's: drawn again, the stacked fills would hide the centre.
      band: banded && !twin ? {name: `${g.arm} ${AGGREGATES[how].band}`,
                               low: g.points.map((p) => p.low ?? p.center),
                               high: g.points.map((p) => p.high ?? p.center)} : null,
    };
  });
  const rate = metric.includes("success");  // success rates on their whole scale, 0 to 1
  const smoothing = weight ? `; each run smoothed first (EMA weight ${weight})` : "";
  lineChart($("#curves"), lines, {
    xTitle: AXIS_TITLES[axis], yTitle: $("#metric").selectedOptions[0].textContent,
    yRange: rate ? [0, 1] : undefined, height: 420, note: AGGREGATES[how].note + smoothing,
  });
  $("#view-link").href = location.href;
}

function drawAtEpoch() {
  const metric = $("#metric").value, epoch = +$("#epoch").value;
  $("#at-epoch tbody").innerHTML = [...arms()].map(([arm, members]) => {
    const values = members.map((m) => [runLabel(m, members), (m.rows.find((r) => r.epoch === epoch) || {})[metric]]);
    const known = values.map((v) => v[1]).filter((v) => v != null);
    const { mean, sd } = known.length ? meanSd(known) : {mean: null, sd: null};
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
    const found = await response.json();
    $("#about").hidden = false;
    $("#about").innerHTML = `Sweep ${found.id}${found.name ? " " + esc(found.name) : ""}: ${sweepGrid(found.request)}` +
      ` · <a href="${found.links.report}">its report</a>`;
    return found.experiments.map((e) => e.id);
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
function redraw() { if (runs.length) { drawCurves(); drawAtEpoch(); } }
keepViewInUrl(["metric", "axis", "smooth", "aggregate"], redraw);
for (const id of ["metric", "axis", "smooth", "aggregate"]) $(`#${id}`).addEventListener("change", redraw);
$("#epoch").addEventListener("input", drawAtEpoch);
load();
