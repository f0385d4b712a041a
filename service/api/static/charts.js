// Line charts over plotly.js, which the service serves from the installed `plotly` package
// (/ui/vendor/plotly.min.js): axes with ticks and titles, the values under the pointer, a
// legend whose entries switch their lines on and off, and a linear / log switch for y.

const PALETTE = ["#06c", "#3a7", "#a60", "#b00", "#708", "#888", "#0aa", "#c5a"];

// A {x, y} line, with `band: {low, high}` for a shaded range around it (drawn first, in its
// legend group, so that hiding the line hides its band).
function lineTraces(lines) {
  const traces = [];
  lines.forEach((line, i) => {
    const color = line.color || PALETTE[i % PALETTE.length];
    const group = `line-${i}`;
    if (line.band) {
      traces.push({x: line.x, y: line.band.high, mode: "lines", line: {width: 0, color},
                   legendgroup: group, showlegend: false, hoverinfo: "skip", name: `${line.name} high`});
      traces.push({x: line.x, y: line.band.low, mode: "lines", line: {width: 0, color},
                   fill: "tonexty", fillcolor: color + "26", legendgroup: group, showlegend: false,
                   hoverinfo: "skip", name: line.band.name});
    }
    traces.push({x: line.x, y: line.y, name: line.name, mode: "lines+markers", legendgroup: group,
                 line: {color, width: 2, dash: line.dash || "solid"}, marker: {size: 5}});
  });
  return traces;
}

// Draw (or redraw in place) a chart of `lines` into `element`. options: xTitle, yTitle,
// yRange ([low, high], else automatic), note (a line of text under the title), logToggle.
function lineChart(element, lines, options) {
  if (!lines.some((line) => line.y.some((v) => v != null))) {
    // Nothing to draw yet: plotly would draw empty traces as NaN paths (a console error).
    Plotly.purge(element);
    element.innerHTML = `<p class="no-values">${options.yTitle}: no values yet</p>`;
    return;
  }
  if (element.querySelector(".no-values")) element.innerHTML = "";
  const layout = {
    margin: {l: 64, r: 40, t: options.note ? 44 : 24, b: 96},  // r: room for the mode bar
    height: options.height || 320,
    hovermode: "x unified",
    hoverlabel: {namelength: -1},  // whole names: arms differ at their ends
    xaxis: {title: {text: options.xTitle}, zeroline: false, showline: true, ticks: "outside",
            rangemode: "nonnegative"},  // epochs and steps start at 0
    yaxis: {title: {text: options.yTitle}, range: options.yRange, zeroline: false,
            showline: true, ticks: "outside", exponentformat: "e", type: options.yType || "linear"},
    legend: {orientation: "h", y: -0.28, x: 0},  // below the plot: it never covers a line
    modebar: {orientation: "v"},  // down the right edge: clear of the linear / log buttons
    annotations: options.note ? [{text: options.note, xref: "paper", yref: "paper", x: 0,
                                  y: 1.12, showarrow: false, xanchor: "left", font: {size: 11}}] : [],
    updatemenus: options.logToggle === false ? [] : [{
      type: "buttons", direction: "right", x: 1, xanchor: "right", y: 1.14, yanchor: "bottom",
      showactive: true, font: {size: 10},
      buttons: [
        {label: "linear", method: "relayout", args: [{"yaxis.type": "linear", "yaxis.range": options.yRange}]},
        {label: "log", method: "relayout", args: [{"yaxis.type": "log", "yaxis.autorange": true}]},
      ],
    }],
  };
  Plotly.react(element, lineTraces(lines), layout,
               {displaylogo: false, responsive: true, modeBarButtonsToRemove: ["select2d", "lasso2d"]});
}

// ---- any metric, on any axis, smoothed and aggregated over seeds -------------------------

// What the x of a row can be: its epoch, its env steps, or the wall-clock time its run had
// taken by its end (its epochs' seconds summed, in minutes: a resumed run's queue time is
// not in it).
const AXIS_TITLES = {
  epoch: "epoch (from 0)",
  env_steps: "env steps (meta-train)",
  wall: "wall-clock minutes (the epochs' seconds, summed)",
};

// The x of each of one run's rows (in epoch order) on `axis`.
function axisValues(rows, axis) {
  if (axis !== "wall") return rows.map((r) => r[axis]);
  let total = 0;
  return rows.map((r) => (total += r.epoch_seconds || 0) / 60);
}

// An exponential moving average, s_t = w s_(t-1) + (1 - w) x_t, from the first value (as
// TensorBoard draws it); missing values stay missing and do not move it. w = 0: the values.
function smoothed(values, weight) {
  let last = null;
  return values.map((v) => {
    if (v == null) return null;
    last = last == null ? v : weight * last + (1 - weight) * v;
    return last;
  });
}

// Student's t 0.975 quantiles for 1-30 degrees of freedom (then the normal's 1.96).
const T975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201,
  2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
  2.060, 2.056, 2.052, 2.048, 2.045, 2.042];

function quantile(sorted, q) {  // linear between order statistics (numpy's default)
  const at = (sorted.length - 1) * q, low = Math.floor(at);
  return sorted[low] + (sorted[Math.min(low + 1, sorted.length - 1)] - sorted[low]) * (at - low);
}

// How the seeds of a group are summed up at one x: a centre and a band (none for one seed).
const AGGREGATES = {
  sd: {band: "± sd", note: "the mean over each group's seeds; its band ± 1 sample sd (none for one seed)"},
  ci: {band: "95 % interval", note: "the mean over each group's seeds; its band the 95 % t interval of the mean (none for one seed)"},
  iqr: {band: "interquartile range", note: "the median over each group's seeds; its band the interquartile range (none for one seed)"},
};

function aggregate(values, how) {
  const n = values.length;
  if (how === "iqr") {
    const sorted = [...values].sort((a, b) => a - b);
    const center = quantile(sorted, 0.5);
    return n > 1 ? {center, low: quantile(sorted, 0.25), high: quantile(sorted, 0.75)} : {center};
  }
  const center = values.reduce((a, b) => a + b, 0) / n;
  if (n < 2) return {center};
  const sd = Math.sqrt(values.reduce((a, v) => a + (v - center) ** 2, 0) / (n - 1));
  const half = how === "ci" ? (T975[n - 2] ?? 1.96) * sd / Math.sqrt(n) : sd;
  return {center, low: center - half, high: center + half};
}

// Runs (each `rows`, in epoch order) summed up epoch by epoch: at each epoch that some run
// has a value, x is the runs' mean x there (they share epochs and steps; wall time differs)
// and the centre and band are of their smoothed values.
function aggregated(runsRows, metric, axis, weight, how) {
  const byEpoch = new Map();
  for (const rows of runsRows) {
    const xs = axisValues(rows, axis), ys = smoothed(rows.map((r) => r[metric]), weight);
    rows.forEach((r, i) => {
      if (ys[i] == null) return;
      if (!byEpoch.has(r.epoch)) byEpoch.set(r.epoch, {xs: [], ys: []});
      byEpoch.get(r.epoch).xs.push(xs[i]);
      byEpoch.get(r.epoch).ys.push(ys[i]);
    });
  }
  return [...byEpoch].sort((a, b) => a[0] - b[0]).map(([, p]) => ({
    x: p.xs.reduce((a, b) => a + b, 0) / p.xs.length, ...aggregate(p.ys, how)}));
}

// The smoothing weight of an <input> (0 to 0.99; anything else is 0).
function smoothingWeight(input) {
  const w = Number(input.value);
  return Number.isFinite(w) && w >= 0 && w < 1 ? w : 0;
}

// The page's view in its address: each control named (by id) is a query parameter, left out
// while it holds its default, so that a link opens the same view; a change is a new history
// entry, and back and forward restore the view they lead to. A value the page does not offer
// falls back to the default.
function keepViewInUrl(ids, redraw) {
  const defaults = Object.fromEntries(ids.map((id) => [id, $(`#${id}`).value]));
  const restore = () => {
    const params = new URLSearchParams(location.search);
    for (const id of ids) {
      const control = $(`#${id}`);
      control.value = params.get(id) ?? defaults[id];
      if (control.value === "" && defaults[id] !== "") control.value = defaults[id];
    }
  };
  for (const id of ids) {
    $(`#${id}`).addEventListener("change", () => {
      const params = new URLSearchParams(location.search);
      for (const key of ids) {
        const value = $(`#${key}`).value;
        if (value === defaults[key]) params.delete(key); else params.set(key, value);
      }
      const query = params.toString();
      const address = location.pathname + (query ? `?${query}` : "");
      if (address !== location.pathname + location.search) history.pushState(null, "", address);
    });
  }
  window.addEventListener("popstate", () => { restore(); redraw(); });
  restore();
}
