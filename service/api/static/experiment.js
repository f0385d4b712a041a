// The page is the same for every id: what it shows comes from the API, with the key.
const ID = decodeURIComponent(location.pathname.split("/").pop());
const FINAL = new Set(JSON.parse(document.body.dataset.finalStatuses));
let CLASSES = {train: [], test: []};  // a task set's train and held-out classes, in its order
const fmt = (v, d = 3) => v == null ? "" : Number(v).toFixed(d);
const COLORS = ["#888", "#3a7", "#06c", "#a60"];
let rows = [], lastEpoch = -1;

function chart(svg, series, yMax, yMin) {
  // series: [{label, points: [[x, y], ...]}]; a line per series, a dot per point.
  const W = +svg.getAttribute("width"), H = +svg.getAttribute("height"), L = 44, B = 28;
  const xs = series.flatMap((s) => s.points.map((p) => p[0]));
  const ys = series.flatMap((s) => s.points.map((p) => p[1]));
  const x0 = Math.min(0, ...xs), x1 = Math.max(1, ...xs);
  const y0 = yMin ?? Math.min(0, ...ys), y1 = yMax ?? Math.max(y0 + 1e-12, ...ys);
  const X = (x) => L + (W - L - 8) * (x - x0) / (x1 - x0 || 1);
  const Y = (y) => H - B - (H - B - 8) * (y - y0) / (y1 - y0 || 1);
  let out = `<line x1="${L}" y1="${H - B}" x2="${W - 8}" y2="${H - B}" stroke="#999"/>
    <line x1="${L}" y1="8" x2="${L}" y2="${H - B}" stroke="#999"/>
    <text x="${L - 4}" y="12" text-anchor="end" font-size="10">${fmt(y1, 3)}</text>
    <text x="${L - 4}" y="${H - B}" text-anchor="end" font-size="10">${fmt(y0, 3)}</text>
    <text x="${W - 8}" y="${H - 8}" text-anchor="end" font-size="10">epoch ${x1}</text>`;
  series.forEach((s, i) => {
    const color = COLORS[i % COLORS.length];
    const pts = s.points.map(([x, y]) => `${X(x)},${Y(y)}`).join(" ");
    out += `<polyline class="series" data-label="${esc(s.label)}" fill="none" stroke="${color}" points="${pts}"/>`;
    out += s.points.map(([x, y]) => `<circle cx="${X(x)}" cy="${Y(y)}" r="2" fill="${color}"/>`).join("");
    out += `<text x="${L + 6 + 110 * i}" y="${H - 8}" font-size="10" fill="${color}">${esc(s.label)}</text>`;
  });
  svg.innerHTML = out;
}

function column(name) {
  return rows.filter((r) => r[name] != null).map((r) => [r.epoch, r[name]]);
}

function draw(experiment) {
  chart($("#chart-success"), [
    {label: "train pre", points: column("train_success_pre")},
    {label: "train post", points: column("train_success_post")},
    {label: "meta-test", points: column("test_success")},
  ], 1);
  chart($("#chart-kl"), [{label: "mean KL", points: column("mean_kl")}], Math.max(experiment.spec.max_kl, ...rows.map((r) => r.mean_kl)));
  const weighted = rows.filter((r) => r.relative_weights);
  $("#weights-figure").hidden = !weighted.length;
  const low = weighted.map((r) => [r.epoch, Math.min(...r.relative_weights)]);
  const high = weighted.map((r) => [r.epoch, Math.max(...r.relative_weights)]);
  // Around 1, the uniform weight: the axis spans the range applied, not 0 to the max.
  if (weighted.length) chart($("#chart-weights"), [{label: "min", points: low}, {label: "max", points: high}],
    undefined, Math.min(...low.map((p) => p[1])));
  drawByClass();
  $("#metrics tbody").innerHTML = rows.map((r) => `<tr><td>${r.epoch}</td><td>${r.env_steps}</td>
    <td>${fmt(r.train_success_pre)}</td><td>${fmt(r.train_success_post)}</td><td>${fmt(r.test_success)}</td>
    <td>${fmt(r.final_test_success)}</td><td>${fmt(r.mean_kl, 5)}</td><td>${r.ls_step}</td>
    <td>${fmt(r.epoch_seconds, 1)}</td></tr>`).join("");
}

function latest(name) {
  const found = rows.filter((r) => r[name] != null);
  return found.length ? found[found.length - 1][name] : null;
}

function drawByClass() {
  const train = latest("train_success_by_class"), test = latest("test_success_by_class");
  const final = latest("final_test_success_by_class");
  $("#by-class").hidden = train == null;
  if (train == null) return;
  $("#train-classes tbody").innerHTML = CLASSES.train.map((name, i) =>
    `<tr><td>${esc(name)}</td><td>${fmt(train[i])}</td></tr>`).join("");
  $("#test-classes tbody").innerHTML = CLASSES.test.map((name, i) =>
    `<tr><td>${esc(name)}</td><td>${fmt(test && test[i])}</td><td>${fmt(final && final[i])}</td></tr>`).join("");
}

async function refresh() {
  const response = await fetch(`/experiments/${encodeURIComponent(ID)}`);
  if (!response.ok) {
    $("#title").textContent = response.status === 404 ? `No experiment ${ID}` : `Experiment ${ID}`;
    $("#summary").textContent = (await response.json()).detail;
    document.title = `metarl: no experiment ${ID}`;
    return;
  }
  const experiment = await response.json();
  $("#title").textContent = `Experiment ${experiment.id}`;
  document.title = `metarl experiment ${experiment.id}`;
  CLASSES = experiment.classes;
  // The final meta-test's true size: N goals of ML1's held-out set, or N of each class.
  const n = experiment.spec.final_test_tasks, perClass = experiment.classes.test.length > 1;
  $("#final-header").textContent = n === 0 ? "final (none)"
    : `final (${n}${perClass ? " per held-out class" : ` of ${experiment.held_out_goals} held-out`})`;
  $("#goal").max = experiment.held_out_goals - 1;
  const fresh = await (await fetch(`/experiments/${ID}/metrics?after=${lastEpoch}`)).json();
  rows = rows.concat(fresh);
  if (rows.length) lastEpoch = rows[rows.length - 1].epoch;
  $("#status").textContent = experiment.status;
  $("#status").className = experiment.status;
  const eta = experiment.eta_seconds == null ? "" : `, about ${(experiment.eta_seconds / 60).toFixed(1)} min to go`;
  $("#summary").textContent = `${experiment.task}, ${experiment.spec.algorithm}, seed ${experiment.seed}: ` +
    `${experiment.epochs_done} of ${experiment.epochs_total} epochs done (numbered from 0), ${experiment.env_steps} env steps${eta}` +
    (experiment.error ? `; error: ${experiment.error}` : "");
  const kept = rows.filter((r) => r.test_success != null).map((r) => r.epoch);
  $("#downloads").innerHTML = `<a href="${experiment.links.csv}">metrics.csv</a> · ` +
    `<a href="${experiment.links.metrics}">metrics (JSON)</a> · ` +
    (rows.length ? `<a href="${experiment.links.policy}">policy (latest)</a>` : "no policy yet") +
    kept.map((e) => ` · <a class="kept" href="${experiment.links.policy}?epoch=${e}">policy after epoch ${e}</a>`).join("");
  $("#history tbody").innerHTML = experiment.history.map((h) => `<tr><td>${esc(h.at)}</td>
    <td class="${h.status}">${h.status}</td><td>${esc(h.reason)}</td>
    <td>${h.provenance ? esc((h.provenance.commit || "no git").slice(0, 12) + (h.provenance.dirty ? "+dirty" : "")) : ""}</td></tr>`).join("");
  $("#spec tbody").innerHTML = Object.entries(experiment.spec).map(([k, v]) =>
    `<tr><td>${esc(k)}</td><td class="value">${esc(JSON.stringify(v))}</td></tr>`).join("");
  draw(experiment);
  if (!FINAL.has(experiment.status)) setTimeout(refresh, 2000);  // live while it runs
}
refresh();
$("#render").addEventListener("click", async () => {
  const experiment = await (await fetch(`/experiments/${ID}`)).json();
  const url = `${experiment.links.video}?goal=${+$("#goal").value}`;
  $("#video-note").textContent = "rendering ...";
  const response = await fetch(url);
  if (!response.ok) { $("#video-note").textContent = (await response.json()).detail; return; }
  $("#video").src = URL.createObjectURL(await response.blob());
  $("#video").hidden = false;
  $("#video-note").textContent = `goal ${+$("#goal").value}: before adaptation, then adapted`;
});
