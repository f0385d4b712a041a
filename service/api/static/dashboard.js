// service.models.Status, rendered into the page by the server
const FINAL = new Set(JSON.parse(document.body.dataset.finalStatuses));
const RUNNING = document.body.dataset.running;
let selected = null, lastEpoch = -1, offset = 0;
let sort = "id", order = "desc";  // newest first until a header is clicked
const chosen = new Set();  // the rows ticked for "compare the selected", kept across refreshes
const PAGE = 50;

const FILTERS = ["status", "task", "algorithm", "sweep", "owner", "tag"];
const control = (name) => document.querySelector(`#filters [name="${name}"]`);

// The `where` box's terms, split at ";": "inner_lr=0.05; final_test_success>0.5".
const whereTerms = () => control("where").value.split(";").map((t) => t.trim()).filter(Boolean);

function filters() {
  const params = new URLSearchParams();
  for (const name of FILTERS) {
    const value = control(name).value.trim();
    if (value) params.set(name, value);
  }
  whereTerms().forEach((term) => params.append("where", term));
  return params;
}

// The view in the page's address: the filters, the grouping, the sort and the ticked runs,
// so that a link opens the same view; each change is a history entry, and back and forward
// restore the view they lead to.
function viewAddress() {
  const params = filters();
  const grouping = control("group_by").value.trim();
  if (grouping) params.set("group_by", grouping);
  if (sort !== "id" || order !== "desc") { params.set("sort", sort); params.set("order", order); }
  if (chosen.size) params.set("chosen", [...chosen].sort((a, b) => a - b).join(","));
  const query = params.toString();
  return location.pathname + (query ? `?${query}` : "");
}

function pushView() {
  const address = viewAddress();
  if (address !== location.pathname + location.search) history.pushState(null, "", address);
}

function restoreView() {
  const params = new URLSearchParams(location.search);
  for (const name of [...FILTERS, "group_by"]) control(name).value = params.get(name) ?? "";
  control("where").value = params.getAll("where").join("; ");
  sort = params.get("sort") ?? "id";
  order = params.get("order") === "asc" ? "asc" : "desc";
  if (!document.querySelector(`th[data-sort="${sort}"]`)) sort = "id";
  chosen.clear();
  for (const id of (params.get("chosen") ?? "").split(",")) if (/^\d+$/.test(id)) chosen.add(Number(id));
  offset = 0;
}

function query() {
  const params = filters();
  for (const [k, v] of Object.entries({sort, order, limit: PAGE, offset})) params.set(k, v);
  return params;
}

const figure = (v) => (v == null ? "-" : v.toFixed(3));
const spread = (s) => (s.n === 0 ? "- (0)"
  : `${s.mean.toFixed(3)}${s.sd == null ? "" : " ± " + s.sd.toFixed(3)} (${s.n})`);

// An experiment's or a sweep's name and its tags, as chips.
const labels = (x) => esc(x.name ?? "") + x.tags.map((t) => `<span class="tag">${esc(t)}</span>`).join("");

function sortWords() {
  if (sort === "id") return order === "desc" ? "newest first" : "oldest first";
  const name = document.querySelector(`th[data-sort="${sort}"]`).textContent;
  return `by ${name}, ${order === "desc" ? "highest" : "lowest"} first`;
}

async function refreshGroups() {
  const fields = document.querySelector('#filters [name="group_by"]').value.trim().split(/[\s,]+/).filter(Boolean);
  $("#groups").hidden = $("#groups-note").hidden = !fields.length;
  if (!fields.length) return;
  const params = filters();
  fields.forEach((f) => params.append("group_by", f));
  const response = await fetch(`/experiment-groups?${params}`);
  if (!response.ok) {
    const detail = (await response.json()).detail;
    $("#groups thead tr").innerHTML = "<th>group by</th>";
    $("#groups tbody").innerHTML = `<tr><td class="error">${esc(detail.map((d) => d.msg).join("; "))}</td></tr>`;
    return;
  }
  const groups = await response.json();
  $("#groups thead tr").innerHTML = [...fields, "runs", "final: mean ± sd (n)", "best: mean ± sd (n)", ""]
    .map((h) => `<th>${esc(h)}</th>`).join("");
  $("#groups tbody").innerHTML = groups.map((g) => `<tr class="group">
    ${fields.map((f) => `<td>${esc(String(g.key[f]))}</td>`).join("")}
    <td class="number">${g.ids.length}</td><td class="number final">${spread(g.final_test_success)}</td>
    <td class="number">${spread(g.best_test_success)}</td>
    <td><a href="/ui/compare?ids=${g.ids.join(",")}">compare</a></td></tr>`).join("");
}

async function refresh() {
  const response = await fetch(`/experiments?${query()}`);
  if (!response.ok) {
    const detail = (await response.json()).detail;
    $("#page-info").textContent = "bad filter: " +
      (Array.isArray(detail) ? detail.map((d) => d.msg).join("; ") : String(detail));
    return;
  }
  const page = await response.json();
  if (!page.items.length && offset > 0) { offset = Math.max(0, offset - PAGE); return refresh(); }
  const last = Math.min(offset + page.items.length, page.total);
  $("#page-info").textContent = `${page.total ? offset + 1 : 0}-${last} of ${page.total}, ${sortWords()}`;
  document.querySelectorAll("th[data-sort]").forEach((th) => {
    th.classList.toggle("sorted-asc", th.dataset.sort === sort && order === "asc");
    th.classList.toggle("sorted-desc", th.dataset.sort === sort && order === "desc");
  });
  const rows = page.items.map((e) => {
    const pct = Math.round(100 * e.epochs_done / e.epochs_total);
    const eta = e.eta_seconds == null ? "" : (e.eta_seconds / 60).toFixed(1) + " min";
    const cancel = !FINAL.has(e.status) && !e.cancel_requested
      ? `<button class="cancel" data-id="${e.id}">cancel</button>` : "";
    const ticked = chosen.has(e.id) ? " checked" : "";
    return `<tr data-id="${e.id}"><td><input type="checkbox" class="choose" data-id="${e.id}"${ticked}></td>
      <td><a href="#" class="pick" data-id="${e.id}">${e.id}</a></td>
      <td class="labels" title="${esc(e.note ?? "")}">${labels(e)}</td>
      <td class="owner">${esc(e.owner ?? "")}</td><td>${esc(e.task)}</td><td class="arm">${esc(e.arm)}</td><td>${e.seed}</td>
      <td class="status ${e.status}">${e.status}</td>
      <td><span class="bar"><div style="width:${pct}%"></div></span>
        <span class="epochs">${e.epochs_done}/${e.epochs_total}</span></td>
      <td>${eta}</td><td class="number best">${figure(e.best_test_success)}</td>
      <td class="number final">${figure(e.final_test_success)}</td>
      <td class="number gain">${signed(e.adaptation_gain)}</td>
      <td class="number sigma">${figure(e.policy_std)}</td>
      <td class="number">${(e.wall_seconds / 60).toFixed(1)}</td>
      <td><a class="page" href="${e.links.page}">page</a> <a href="${e.links.csv}">csv</a> <a href="${e.links.plot}">plot</a></td>
      <td>${cancel}</td></tr>`;
  });
  $("#experiments tbody").innerHTML = rows.join("");
  await refreshGroups();
  if (selected === null && page.items.length) {
    // A running experiment if there is one, else the newest: never an empty image.
    const running = page.items.find((e) => e.status === RUNNING);
    select((running || page.items[0]).id);
  }
  const sweeps = await (await fetch("/sweeps")).json();
  $("#sweeps tbody").innerHTML = sweeps.map((s) => `<tr><td>${s.id} ${labels(s)}</td>
    <td class="grid">${sweepGrid(s.request)}</td><td>${sweepStatus(s.counts)}${stoppingRule(s.sequential)}</td>
    <td><a href="${s.links.csv}">csv</a> <a href="${s.links.plot}">plot</a>
    <a href="${s.links.report}">report</a> <a class="compare" href="${s.links.compare}">compare</a></td></tr>`).join("");
}

function sweepStatus(counts) {
  // {"succeeded": 3, "running": 1} -> a bar of the finished share and "3 succeeded, 1 running"
  const total = Object.values(counts).reduce((a, b) => a + b, 0);
  const done = Object.entries(counts).filter(([k]) => FINAL.has(k)).reduce((a, [, n]) => a + n, 0);
  const pct = total ? Math.round(100 * done / total) : 0;
  const words = Object.entries(counts).map(([k, n]) => `${n} ${esc(k)}`).join(", ");
  return `<span class="bar"><div style="width:${pct}%"></div></span>
    <span class="sweep-status">${words || "empty"}</span>`;
}

// A sequential sweep's state under its status ("stopping rule: stopped after 13 pairs,
// equivalent"), the answer in words as its title.
function stoppingRule(state) {
  if (!state) return "";
  const what = state.state === "running"
    ? `running, ${state.differences.length} pairs complete`
    : `stopped after ${state.looks[state.looks.length - 1].pairs} pairs, ${state.verdict}`;
  return `<div class="stopping-rule" title="${esc(state.summary)}">stopping rule: ${esc(what)}</div>`;
}

function select(id) {
  selected = id; lastEpoch = -1;
  $("#no-curve").hidden = true; $("#curve").hidden = false;
  $("#curve-title").textContent = `(experiment ${id})`;
  pollCurve();
}

async function pollCurve() {
  if (selected === null) return;
  const rows = await (await fetch(`/experiments/${selected}/metrics?after=${lastEpoch}`)).json();
  if (rows.length || lastEpoch === -1) {
    if (rows.length) lastEpoch = rows[rows.length - 1].epoch;
    showImage($("#curve"), `/experiments/${selected}/plot.svg?upto=${lastEpoch}`);
  }
}

document.querySelectorAll("#filters select, #filters input").forEach((el) =>
  el.addEventListener("change", () => { offset = 0; pushView(); refresh(); }));
$("#newer").addEventListener("click", () => { offset = Math.max(0, offset - PAGE); refresh(); });
$("#older").addEventListener("click", () => { offset += PAGE; refresh(); });

document.querySelectorAll("th[data-sort]").forEach((th) => th.addEventListener("click", () => {
  // A new column starts with its best first: highest results, newest ids; a second click flips.
  order = th.dataset.sort === sort ? (order === "desc" ? "asc" : "desc")
    : (["task", "status"].includes(th.dataset.sort) ? "asc" : "desc");
  sort = th.dataset.sort; offset = 0; pushView(); refresh();
}));

function showChosen() {
  $("#compare-selected").disabled = chosen.size < 1;
  $("#selected-count").textContent = chosen.size ? `${chosen.size} selected` : "";
}

$("#compare-selected").addEventListener("click", () => {
  location.href = `/ui/compare?ids=${[...chosen].sort((a, b) => a - b).join(",")}`;
});

document.addEventListener("change", (event) => {
  const t = event.target;
  if (!t.classList.contains("choose")) return;
  const id = Number(t.dataset.id);
  if (t.checked) chosen.add(id); else chosen.delete(id);
  showChosen();
  pushView();
});

document.addEventListener("click", async (event) => {
  const t = event.target;
  if (t.classList.contains("cancel")) {
    await fetch(`/experiments/${t.dataset.id}/cancel`, {method: "POST"});
    refresh();
  } else if (t.classList.contains("pick")) {
    event.preventDefault();
    select(Number(t.dataset.id));
  }
});

$("#submit").addEventListener("submit", async (event) => {
  event.preventDefault();
  const form = new FormData(event.target);
  document.querySelectorAll(".error").forEach((el) => (el.textContent = ""));
  let settings;
  try { settings = JSON.parse(form.get("settings") || "{}"); }
  catch (e) { $('[data-for="settings"]').textContent = "not valid JSON"; return; }
  const number = (v) => (v.trim() !== "" && !isNaN(Number(v)) ? Number(v) : v);
  const seeds = form.get("seeds").trim();
  const name = form.get("name").trim();
  let url, body;
  if (seeds) {
    url = "/sweeps";
    body = {tasks: [form.get("task")], algorithms: [form.get("algorithm")],
            seeds: seeds.split(/[\s,]+/).map(number),
            settings: {...settings, epochs: number(form.get("epochs"))}, ...(name ? {name} : {})};
  } else {
    url = "/experiments" + (name ? `?${new URLSearchParams({name})}` : "");
    body = {...settings, task: form.get("task"), algorithm: form.get("algorithm"),
            seed: number(form.get("seed")), epochs: number(form.get("epochs"))};
  }
  const response = await fetch(url, {method: "POST", headers: {"content-type": "application/json"},
                                     body: JSON.stringify(body)});
  const answer = await response.json();
  if (response.status === 422) {
    for (const error of answer.detail) {
      const field = error.loc.filter((p) => p !== "body" && p !== "settings")[0] || "settings";
      const slot = document.querySelector(`[data-for="${field}"]`) || $('[data-for="settings"]');
      slot.textContent = `${field}: ${error.msg}`;
    }
    $("#submit-result").textContent = "rejected";
  } else if (response.ok) {
    $("#submit-result").textContent = url === "/sweeps"
      ? `created sweep ${answer.id}` : `created experiment ${answer.id}`;
    refresh();
  } else {
    $("#submit-result").textContent = `error ${response.status}: ${JSON.stringify(answer.detail)}`;
  }
});

window.addEventListener("popstate", () => { restoreView(); showChosen(); refresh(); });
restoreView();
showChosen();
refresh();
setInterval(refresh, 2000);
setInterval(pollCurve, 2000);
