// The page is the same for every id: what it shows comes from the API, with the key.
const ID = decodeURIComponent(location.pathname.split("/").pop());
const FINAL = new Set(JSON.parse(document.body.dataset.finalStatuses));
let CLASSES = {train: [], test: []};  // a task set's train and held-out classes, in its order
const fmt = (v, d = 3) => v == null ? "" : Number(v).toFixed(d);
let rows = [], lastEpoch = -1;

function series(name) {
  // The rows that have a value of `name`, smoothed as chosen, against the chosen x.
  const xs = axisValues(rows, $("#axis").value);
  const ys = smoothed(rows.map((r) => r[name]), smoothingWeight($("#smooth")));
  const kept = ys.map((y, i) => i).filter((i) => ys[i] != null);
  return {x: kept.map((i) => xs[i]), y: kept.map((i) => ys[i])};
}

function xTitle() {
  return AXIS_TITLES[$("#axis").value];
}

// Below this, the weights' spread is rounding, not weighting: the chart says there is none.
const NO_SPREAD = 1e-9;

function draw(experiment) {
  lineChart($("#chart-success"), [
    {name: "train pre", ...series("train_success_pre"), color: "#888"},
    {name: "train post", ...series("train_success_post"), color: "#3a7"},
    {name: "meta-test", ...series("test_success"), color: "#06c"},
  ], {xTitle: xTitle(), yTitle: "success rate", yRange: [0, 1]});
  const kl = series("mean_kl");
  const bound = experiment.spec.max_kl;
  lineChart($("#chart-kl"), [
    {name: "mean KL", ...kl, color: "#a60"},
    {name: `max_kl ${bound}`, x: kl.x, y: kl.x.map(() => bound), color: "#b00", dash: "dash"},
  ], {xTitle: xTitle(), yTitle: "mean KL", yRange: [0, 1.1 * Math.max(bound, ...kl.y)]});
  const metric = $("#metric").value, label = $("#metric").selectedOptions[0].textContent;
  lineChart($("#chart-any"), [{name: label, ...series(metric), color: "#06c"}], {
    xTitle: xTitle(), yTitle: label, yRange: metric.includes("success") ? [0, 1] : undefined});
  const weighted = rows.filter((r) => r.relative_weights);
  $("#weights-figure").hidden = !weighted.length;
  if (weighted.length) {
    const allX = axisValues(rows, $("#axis").value);
    const x = rows.flatMap((r, i) => (r.relative_weights ? [allX[i]] : []));
    const low = weighted.map((r) => Math.min(...r.relative_weights));
    const high = weighted.map((r) => Math.max(...r.relative_weights));
    const widest = Math.max(...high.map((h, i) => h - low[i]));
    // At least 1 ± 0.05: a spread of 1e-8 is drawn flat, as it is, and the note gives it.
    const yRange = [Math.min(0.95, ...low) - 0.01, Math.max(1.05, ...high) + 0.01];
    const note = widest < NO_SPREAD ? "no spread: every weight applied is 1 (uniform)"
      : `largest spread (max − min) ${widest.toPrecision(3)}`;
    lineChart($("#chart-weights"), [
      {name: "largest weight", x, y: high, color: "#708"},
      {name: "smallest weight", x, y: low, color: "#0aa"},
    ], {xTitle: xTitle(), yTitle: "relative weight", yRange, note});
  }
  drawByClass();
  $("#metrics tbody").innerHTML = rows.map((r) => `<tr><td>${r.epoch}</td><td>${r.env_steps}</td>
    <td>${fmt(r.train_success_pre)}</td><td>${fmt(r.train_success_post)}</td><td>${fmt(r.test_success)}</td>
    <td>${fmt(r.final_test_success)}</td><td>${fmt(r.final_test_success_mean_action)}</td>
    <td>${fmt(r.policy_std)}</td><td>${fmt(r.mean_kl, 5)}</td><td>${r.ls_step}</td>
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
  $("#scores").textContent = [["best", experiment.best_test_success], ["final", experiment.final_test_success]]
    .filter(([, v]) => v != null).map(([what, v]) => `${what} ${fmt(v)}`).join(" · ");
  showLabels(experiment);
  const eta = experiment.eta_seconds == null ? "" : `, about ${(experiment.eta_seconds / 60).toFixed(1)} min to go`;
  $("#summary").textContent = `${experiment.task}, ${experiment.spec.algorithm}, seed ${experiment.seed}: ` +
    `${experiment.epochs_done} of ${experiment.epochs_total} epochs done (numbered from 0), ${experiment.env_steps} env steps${eta}` +
    (experiment.error ? `; error: ${experiment.error}` : "");
  const kept = rows.filter((r) => r.test_success != null).map((r) => r.epoch);
  $("#downloads").innerHTML = `<a href="${experiment.links.csv}">metrics.csv</a> · ` +
    `<a href="${experiment.links.metrics}">metrics (JSON)</a> · ` +
    (rows.length ? `<a href="${experiment.links.policy}">policy (latest)</a>` : "no policy yet") +
    kept.map((e) => ` · <a class="kept" href="${experiment.links.policy}?epoch=${e}">policy after epoch ${e}</a>`).join("");
  keptEpochs(kept);
  $("#history tbody").innerHTML = experiment.history.map((h) => `<tr><td>${esc(h.at)}</td>
    <td class="${h.status}">${h.status}</td><td>${esc(h.reason)}</td>
    <td>${h.provenance ? esc((h.provenance.commit || "no git").slice(0, 12) + (h.provenance.dirty ? "+dirty" : "")) : ""}</td></tr>`).join("");
  $("#spec tbody").innerHTML = Object.entries(experiment.spec).map(([k, v]) =>
    `<tr><td>${esc(k)}</td><td class="value">${esc(JSON.stringify(v))}</td></tr>`).join("");
  await showAdaptation(experiment);
  shown = experiment;
  draw(experiment);
  await showFamily(experiment);
  if (!FINAL.has(experiment.status)) setTimeout(refresh, 2000);  // live while it runs
}

// The name, tags and note as stored, in a form that PATCHes them (the owner's or an
// admin's key; a refusal is shown beside it). A field being edited is left alone while the
// page refreshes.
let labelsShownFor = null;
function showLabels(experiment) {
  const form = $("#labels");
  if (form.contains(document.activeElement) && labelsShownFor === experiment.id) return;
  labelsShownFor = experiment.id;
  $("#label-name").value = experiment.name ?? "";
  $("#label-tags").value = experiment.tags.join(", ");
  $("#label-note").value = experiment.note ?? "";
}

$("#labels").addEventListener("submit", async (event) => {
  event.preventDefault();
  const tags = $("#label-tags").value.split(",").map((t) => t.trim()).filter((t) => t);
  const body = {name: $("#label-name").value.trim() || null, tags, note: $("#label-note").value.trim() || null};
  const response = await fetch(`/experiments/${encodeURIComponent(ID)}`, {
    method: "PATCH", headers: {"content-type": "application/json"}, body: JSON.stringify(body)});
  const answer = await response.json();
  const result = $("#label-result");
  result.className = response.ok ? "" : "refused";
  result.textContent = response.ok ? "saved" : `refused (${response.status}): ${
    typeof answer.detail === "string" ? answer.detail : answer.detail.map((d) => `${d.loc.slice(1).join(".")}: ${d.msg}`).join("; ")}`;
  if (response.ok) { document.activeElement.blur(); showLabels(answer); }
});

async function showAdaptation(experiment) {
  // The gain as the runs table has it while the run goes on; once it is finished, the
  // report's, with its block bootstrap interval (core/analysis/adaptation.py).
  const sigma = `final sigma ${fmt(experiment.policy_std) || "-"}`;
  let text = `Adaptation gain (last half of the epochs done): ${signed(experiment.adaptation_gain)}; ${sigma}`;
  if (experiment.status === "succeeded") {
    const response = await fetch(`/reports?ids=${experiment.id}&format=json`);
    const gain = response.ok ? (await response.json()).adaptation[0]?.gain : null;
    if (gain) {
      const s = gain.success, r = gain.mean_return;
      text = `Adaptation gain over epochs ${gain.first_epoch}-${gain.last_epoch}: success ` +
        `${signed(s.mean)} [${signed(s.low)}, ${signed(s.high)}], return ${signed(r.mean, 1)} ` +
        `[${signed(r.low, 1)}, ${signed(r.high, 1)}] (95 % block bootstrap); ${sigma}`;
    }
  }
  $("#adaptation").textContent = text;
}

let sweep = null;  // the experiment's sweep, read once: its grid and members do not change

async function showFamily(experiment) {
  // Breadcrumbs, and the sweep's grid with links to the sibling runs and their comparison.
  if (experiment.sweep_id == null) {
    $("#crumbs").innerHTML = `<a href="/">all experiments</a> › experiment ${experiment.id}`;
    return;
  }
  if (sweep === null) {
    const response = await fetch(`/sweeps/${experiment.sweep_id}`);
    if (!response.ok) return;
    sweep = await response.json();
  }
  $("#crumbs").innerHTML = `<a href="/">all experiments</a> › <a class="sweep" href="${sweep.links.compare}">sweep ${sweep.id}</a>` +
    ` › experiment ${experiment.id}`;

  const siblings = sweep.experiments.map((e) => e.id === experiment.id
    ? `<strong>${e.id}</strong>`
    : `<a class="sibling" href="${e.links.page}" title="${esc(`${e.task} ${e.arm} seed ${e.seed}`)}">${e.id}</a>`);
  $("#family").hidden = false;
  $("#family").innerHTML = `Sweep ${sweep.id}: ${sweepGrid(sweep.request)}.` +
    ` Its runs: ${siblings.join(" · ")} · <a class="compare" href="${sweep.links.compare}">compare them</a>`;
}
let shown = null;  // the experiment last drawn, for a redraw on another x
const redraw = () => { if (shown) draw(shown); };
keepViewInUrl(["axis", "smooth", "metric"], redraw);
for (const id of ["axis", "smooth", "metric"]) $(`#${id}`).addEventListener("change", redraw);
refresh();
function keptEpochs(kept) {
  // The epochs whose policy was kept, as choices for a video; the choice stays as it was.
  const select = $("#video-epoch"), chosen = select.value;
  select.innerHTML = `<option value="">latest</option>` +
    kept.map((e) => `<option value="${e}">${e}</option>`).join("");
  select.value = kept.includes(Number(chosen)) ? chosen : "";
}

// Each video asked for joins the panel, side by side: one policy on several goals, or one
// goal across kept epochs.
$("#render").addEventListener("click", async () => {
  const experiment = await (await fetch(`/experiments/${ID}`)).json();
  const goal = +$("#goal").value, epoch = $("#video-epoch").value;
  const url = `${experiment.links.video}?goal=${goal}` + (epoch === "" ? "" : `&epoch=${epoch}`);
  const started = Date.now();
  let response = await fetch(url);
  while (response.status === 202) {  // rendering in the background: ask again shortly
    $("#video-note").textContent = `rendering ... ${Math.round((Date.now() - started) / 1000)} s`;
    await new Promise((done) => setTimeout(done, 1000 * (+response.headers.get("retry-after") || 2)));
    response = await fetch(url);
  }
  if (!response.ok) { $("#video-note").textContent = (await response.json()).detail; return; }
  const figure = document.createElement("figure");
  const when = epoch === "" ? "latest policy" : `policy after epoch ${epoch}`;
  figure.innerHTML = `<img class="video" alt="the policy before and after adaptation">
    <figcaption>${esc(when)}, goal ${goal} <button type="button" class="remove">remove</button></figcaption>`;
  figure.querySelector("img").src = URL.createObjectURL(await response.blob());
  figure.querySelector(".remove").addEventListener("click", () => figure.remove());
  $("#media").append(figure);
  $("#video-note").textContent = `goal ${goal}: before adaptation, then adapted`;
});
