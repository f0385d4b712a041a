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
