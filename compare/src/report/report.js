// Draws the report's figures (see interactive.rs for the data) with uPlot. Panels of one
// figure share their x zoom and their cursor; `window.guidancePlots` lists every chart, for
// the browser test and for anyone poking at the page from the console.
(function () {
  "use strict";
  var el = document.getElementById("guidance-figures");
  if (!el || typeof uPlot === "undefined") return;
  var figures = JSON.parse(el.textContent);
  var plots = [];
  window.guidancePlots = plots;
  var mode = "t";

  // A Float32Array as it is (uPlot draws typed arrays), or, where it has gaps (NaN), an
  // Array with nulls, which uPlot leaves undrawn.
  function floats(b64) {
    var s = atob(b64), n = s.length, bytes = new Uint8Array(n);
    for (var i = 0; i < n; i++) bytes[i] = s.charCodeAt(i);
    var f = new Float32Array(bytes.buffer), gaps = false;
    for (var j = 0; j < f.length && !gaps; j++) gaps = f[j] !== f[j];
    if (!gaps) return f;
    var out = new Array(f.length);
    for (var k = 0; k < f.length; k++) out[k] = f[k] !== f[k] ? null : f[k];
    return out;
  }

  function width(node) {
    return Math.max(320, Math.min(1180, (node.clientWidth || 1000) - 10));
  }

  // Markers, spans, reference lines and error bars, drawn over uPlot's own drawing.
  function overlays(panel, arrays) {
    return function (u) {
      var ctx = u.ctx, top = u.bbox.top, h = u.bbox.height, dpr = uPlot.pxRatio;
      ctx.save();
      ctx.beginPath();
      ctx.rect(u.bbox.left, u.bbox.top, u.bbox.width, u.bbox.height);
      ctx.clip();
      ctx.textAlign = "left";
      ctx.textBaseline = "alphabetic";
      ctx.font = 10 * dpr + "px sans-serif";
      panel.spans.forEach(function (s) {
        var a = s.from[mode], b = s.to[mode];
        if (a == null || b == null) return;
        var x0 = u.valToPos(a, "x", true), x1 = u.valToPos(b, "x", true);
        ctx.fillStyle = "rgba(0,120,0,0.06)";
        ctx.fillRect(x0, top, x1 - x0, h);
        ctx.fillStyle = "#060";
        ctx.font = 10 * dpr + "px sans-serif";
        ctx.fillText(s.label, Math.max(x0, u.bbox.left) + 3 * dpr, top + h - 4 * dpr);
      });
      ctx.setLineDash([4 * dpr, 3 * dpr]);
      panel.markers.forEach(function (m) {
        var v = m.at[mode];
        if (v == null) return;
        var x = u.valToPos(v, "x", true);
        if (x < u.bbox.left || x > u.bbox.left + u.bbox.width) return;
        ctx.strokeStyle = "#888";
        ctx.beginPath(); ctx.moveTo(x, top); ctx.lineTo(x, top + h); ctx.stroke();
        ctx.fillStyle = "#555";
        ctx.font = 10 * dpr + "px sans-serif";
        ctx.fillText(m.label, x + 2 * dpr, top + 10 * dpr);
      });
      panel.y_refs.forEach(function (r) {
        var y = u.valToPos(r[1], "y", true);
        ctx.strokeStyle = "#d00";
        ctx.beginPath(); ctx.moveTo(u.bbox.left, y); ctx.lineTo(u.bbox.left + u.bbox.width, y); ctx.stroke();
        ctx.fillStyle = "#d00";
        ctx.fillText(r[0], u.bbox.left + 4 * dpr, y - 3 * dpr);
      });
      ctx.setLineDash([]);
      panel.series.forEach(function (s, k) {
        if (s.sigma == null || !u.series[k + 1].show) return;
        var ys = u.data[k + 1], sig = arrays[s.sigma], xs = u.data[0];
        ctx.strokeStyle = s.color;
        for (var i = 0; i < ys.length; i++) {
          if (ys[i] == null || sig[i] == null) continue;
          var x = u.valToPos(xs[i], "x", true);
          var y0 = u.valToPos(ys[i] - sig[i], "y", true), y1 = u.valToPos(ys[i] + sig[i], "y", true);
          ctx.beginPath(); ctx.moveTo(x, y0); ctx.lineTo(x, y1);
          ctx.moveTo(x - 3 * dpr, y0); ctx.lineTo(x + 3 * dpr, y0);
          ctx.moveTo(x - 3 * dpr, y1); ctx.lineTo(x + 3 * dpr, y1); ctx.stroke();
        }
      });
      ctx.restore();
    };
  }

  function xLabel(fig) {
    var m = fig.x_modes.filter(function (x) { return x.key === mode; })[0] || fig.x_modes[0];
    return m ? m.label : "";
  }

  function modeOf(fig) {
    return fig.x_modes.some(function (x) { return x.key === mode; }) ? mode : fig.x_modes[0].key;
  }

  // x values of a derived mode: the source x through the figure's map, linearly (both
  // ascending, so one pass).
  function derived(fig, panel, xm, arrays) {
    var d = fig.x_derived[xm], src = arrays[panel.x[d[0]]], from = arrays[d[1]], to = arrays[d[2]];
    var out = new Array(src.length), k = 0, n = from.length;
    for (var i = 0; i < src.length; i++) {
      var x = src[i];
      if (x == null || n === 0) { out[i] = null; continue; }
      while (k < n - 2 && from[k + 1] <= x) k++;
      var x0 = from[k], x1 = from[Math.min(k + 1, n - 1)], y0 = to[k], y1 = to[Math.min(k + 1, n - 1)];
      out[i] = x1 > x0 ? y0 + (y1 - y0) * Math.min(Math.max((x - x0) / (x1 - x0), 0), 1) : y0;
    }
    return out;
  }

  function panelData(fig, panel, arrays) {
    var xm = modeOf(fig);
    var xs = panel.x[xm] != null ? arrays[panel.x[xm]] : derived(fig, panel, xm, arrays);
    return [xs].concat(panel.series.map(function (s) { return arrays[s.data]; }));
  }

  function seriesFigure(fig, node) {
    var arrays = fig.arrays.map(floats);
    var members = [];
    var syncing = false;
    fig.panels.forEach(function (panel) {
      var refs = panel.y_refs.map(function (r) { return r[1]; });
      var errs = panel.series.map(function (s) { return s.sigma; });
      var opts = {
        title: panel.title,
        width: width(node),
        height: fig.panels.length > 2 ? 170 : 240,
        cursor: { sync: { key: fig.key, setSeries: false }, drag: { x: true, y: false } },
        scales: {
          // Runs of a campaign sit at integer x: half a run of room on either side.
          // (Only the data's own extent is padded: a zoom passes through unchanged.)
          x: panel.x_names ? { time: false, range: function (u, lo, hi) {
            var last = panel.x_names.length - 1;
            return lo === 0 && hi === last ? [-0.5, last + 0.5] : [lo, hi];
          } } : { time: false },
          y: {
            range: function (u, lo, hi) {
              refs.forEach(function (v) { lo = Math.min(lo, v); hi = Math.max(hi, v); });
              errs.forEach(function (sg, k) {
                if (sg == null) return;
                var ys = u.data[k + 1], e = arrays[sg];
                for (var i = 0; i < ys.length; i++) {
                  if (ys[i] == null || e[i] == null) continue;
                  lo = Math.min(lo, ys[i] - e[i]); hi = Math.max(hi, ys[i] + e[i]);
                }
              });
              if (lo == null || hi == null) return [0, 1];
              var pad = Math.max((hi - lo) * 0.05, 1e-3);
              return [lo - pad, hi + pad];
            },
          },
        },
        axes: [
          {
            label: xLabel(fig),
            values: panel.x_names ? function (u, splits) {
              return splits.map(function (v) { return Number.isInteger(v) ? panel.x_names[v] || "" : ""; });
            } : undefined,
            incrs: panel.x_names ? [1, 2, 5, 10, 20, 50, 100] : undefined,
          },
          { label: panel.y_label, size: 60 },
        ],
        series: [{ label: xLabel(fig) }].concat(panel.series.map(function (s) {
          return {
            label: s.label,
            stroke: s.color,
            width: 1.25,
            points: s.points ? { show: true, size: 6, fill: s.color } : { show: false },
            spanGaps: s.points,
          };
        })),
        hooks: {
          draw: [overlays(panel, arrays)],
          setScale: [function (u, key) {
            if (key !== "x" || syncing) return;
            syncing = true;
            var lo = u.scales.x.min, hi = u.scales.x.max;
            // uPlot commits scales later, outside this guard: only a real change is passed on.
            members.forEach(function (o) {
              if (o !== u && (o.scales.x.min !== lo || o.scales.x.max !== hi)) o.setScale("x", { min: lo, max: hi });
            });
            syncing = false;
          }],
        },
      };
      var div = document.createElement("div");
      node.appendChild(div);
      var u = new uPlot(opts, panelData(fig, panel, arrays), div);
      members.push(u);
      plots.push({ figure: fig.key, panel: panel.title, plot: u });
    });
  }

  // The line in plan (equal scale on both axes) with the marked points: no zoom needed.
  function planFigure(fig, node) {
    var arrays = fig.arrays.map(floats);
    fig.panels.forEach(function (panel) {
      var xs = arrays[panel.x.x], ys = arrays[panel.series[0].data];
      var canvas = document.createElement("canvas");
      var w = width(node), h = 360, dpr = window.devicePixelRatio || 1;
      canvas.width = w * dpr; canvas.height = h * dpr;
      canvas.style.width = w + "px"; canvas.style.height = h + "px";
      canvas.className = "plan";
      canvas.title = panel.title;
      node.appendChild(canvas);
      var ctx = canvas.getContext("2d");
      var x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
      for (var i = 0; i < xs.length; i++) {
        if (xs[i] == null || ys[i] == null) continue;
        x0 = Math.min(x0, xs[i]); x1 = Math.max(x1, xs[i]); y0 = Math.min(y0, ys[i]); y1 = Math.max(y1, ys[i]);
      }
      var pad = 40, k = Math.min((w - 2 * pad) / Math.max(x1 - x0, 1), (h - 2 * pad) / Math.max(y1 - y0, 1));
      function px(x) { return (pad + (x - x0) * k) * dpr; }
      function py(y) { return (h - pad - (y - y0) * k) * dpr; }
      ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, canvas.width, canvas.height);
      ctx.strokeStyle = "#333"; ctx.lineWidth = 2 * dpr;
      ctx.beginPath();
      for (var j = 0; j < xs.length; j++) {
        if (xs[j] == null) continue;
        if (j === 0) ctx.moveTo(px(xs[j]), py(ys[j])); else ctx.lineTo(px(xs[j]), py(ys[j]));
      }
      ctx.stroke();
      ctx.font = 11 * dpr + "px sans-serif";
      panel.markers.forEach(function (m, n) {
        var mx = m.at.x, my = m.at.y, risky = m.label.indexOf("risk") >= 0, watch = m.label.indexOf("watch") >= 0;
        ctx.fillStyle = risky ? "#c00" : watch ? "#d80" : "#2a6";
        ctx.beginPath(); ctx.arc(px(mx), py(my), 5 * dpr, 0, 2 * Math.PI); ctx.fill();
        ctx.fillStyle = "#222";
        ctx.fillText(m.label, px(mx) + 7 * dpr, py(my) + (n % 2 ? 14 : -6) * dpr);
      });
      ctx.fillStyle = "#555";
      ctx.fillText("plan view, equal scale; " + Math.round(x1 - x0) + " m × " + Math.round(y1 - y0) + " m", 8 * dpr, 14 * dpr);
      plots.push({ figure: fig.key, panel: panel.title, canvas: canvas });
    });
  }

  // (Re)draws every figure: a change of x mode rebuilds the charts with the other x axis.
  function drawAll() {
    plots.forEach(function (p) { if (p.plot) p.plot.destroy(); });
    plots.length = 0;
    figures.forEach(function (fig) {
      var node = document.querySelector('.iplot[data-figure="' + fig.key + '"]');
      if (!node) return;
      node.textContent = "";
      var h = document.createElement("h3");
      h.textContent = fig.title;
      node.appendChild(h);
      if (fig.kind === "plan") planFigure(fig, node); else seriesFigure(fig, node);
    });
  }
  var t0 = performance.now();
  drawAll();
  window.guidanceDrawMs = performance.now() - t0;

  Array.prototype.forEach.call(document.querySelectorAll('input[name="xmode"]'), function (r) {
    r.addEventListener("change", function () {
      if (!r.checked) return;
      mode = r.value;
      var t0 = performance.now();
  drawAll();
  window.guidanceDrawMs = performance.now() - t0;
    });
  });
})();
