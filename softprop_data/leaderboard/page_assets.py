"""The page's inline CSS and script: tabs, sortable columns, and the 3-D viewer (Canvas 2D, no WebGL, no library).

The viewer reads each entry's frames from ``window.SOFTPROP_VIEWERS``, which the ``viewers/*.js`` files
fill (loaded by ``<script src>``, so the page works from a file:// URL, where Chromium refuses
``fetch``). It decodes the int16 and uint16 arrays (``viewer_data``), projects the points
orthographically, seen first from the frame's view where it has a pose, draws the farthest first,
and colours each point by its distance to the other cloud on the board's shared scale. Drag rotates,
the wheel zooms, a double click resets; buttons pick the frame and truth, prediction or both.
"""

from __future__ import annotations

__all__ = ["COLOUR_STOPS", "SCRIPT", "STYLE"]

COLOUR_STOPS = ((40, 60, 190), (30, 160, 170), (120, 190, 60), (240, 170, 30), (200, 30, 30))
"""The distance colours, from 0 mm to the board's scale and beyond (the legend's CSS gradient is the same)."""
_RAMP = ", ".join(f"rgb({red},{green},{blue})" for red, green, blue in COLOUR_STOPS)
_JS_STOPS = ",".join(f"[{red},{green},{blue}]" for red, green, blue in COLOUR_STOPS)

STYLE = (
    """
body { font-family: system-ui, sans-serif; margin: 2rem auto; max-width: 72rem; padding: 0 1rem; color: #222; }
p.intro { font-size: 1.05rem; max-width: 60rem; }
p.meta, section.about p { color: #555; max-width: 60rem; }
p.tests { font-size: 1.05rem; margin: .3rem 0 .6rem; }
nav.tabs { display: flex; flex-direction: column; gap: .35rem; border-bottom: 2px solid #4477aa;
  margin: 1.5rem 0 1rem; padding-bottom: .5rem; }
nav.tabs .group { display: flex; flex-wrap: wrap; align-items: center; gap: .25rem; }
nav.tabs .group-name { font-weight: bold; min-width: 7rem; }
nav.tabs details.group summary { font-weight: bold; color: #555; }
nav.tabs details.group .folded { display: flex; flex-wrap: wrap; gap: .25rem; margin-top: .3rem; }
nav.tabs button { border: 1px solid #ccc; background: #f3f3f3; padding: .3rem .7rem; cursor: pointer;
  font: inherit; border-radius: 3px; }
nav.tabs button[aria-selected="true"] { background: #4477aa; color: #fff; border-color: #4477aa; }
table { border-collapse: collapse; margin: .5rem 0 1rem; }
div.wide { overflow-x: auto; }
table.ranking td.text { white-space: nowrap; }
th, td { padding: .3rem .6rem; border-bottom: 1px solid #ddd; text-align: right; }
th.text, td.text { text-align: left; }
th button { border: none; background: none; font: inherit; font-weight: bold; cursor: pointer; padding: 0; }
th[aria-sort="ascending"] button::after { content: " \\25B2"; }
th[aria-sort="descending"] button::after { content: " \\25BC"; }
tbody tr:nth-child(odd) { background: #f7f9fc; }
span.badge { font-size: .75rem; background: #e8eef7; color: #335; border: 1px solid #b8c6dd; border-radius: 3px;
  padding: 0 .3rem; margin-left: .4rem; font-style: normal; }
svg.chart text { font-size: 12px; fill: #333; }
svg.chart rect.bar { fill: #4477aa; }
svg.chart circle.median { fill: #fff; stroke: #222; stroke-width: 1.5; }
svg.chart line.p95 { stroke: #cc3311; stroke-width: 3; }
svg.chart line.axis { stroke: #999; }
svg.chart line.floor { stroke: #228833; stroke-width: 2; stroke-dasharray: 4 3; }
tfoot tr.floor td { font-style: italic; color: #555; border-top: 2px solid #aaa; }
tfoot tr.floor td.text { white-space: nowrap; }
p.note { font-weight: bold; }
details { margin: .3rem 0; }
summary { cursor: pointer; }
div.viewers { display: flex; flex-wrap: wrap; gap: 1rem; }
figure.viewer { margin: 0; border: 1px solid #ddd; padding: .5rem; width: 400px; }
figure.viewer canvas { display: block; border: 1px solid #eee; cursor: grab; touch-action: none; }
figure.viewer button { font: inherit; font-size: .85rem; border: 1px solid #ccc; background: #f3f3f3;
  padding: .15rem .4rem; cursor: pointer; border-radius: 3px; margin: .1rem 0; }
figure.viewer button[aria-pressed="true"] { background: #4477aa; color: #fff; border-color: #4477aa; }
figure.viewer p.caption { font-size: .85rem; color: #333; margin: .3rem 0 0; min-height: 2.4em; }
p.legend { font-size: .9rem; color: #444; }
span.ramp { display: inline-block; width: 10rem; height: .8rem; vertical-align: middle; margin: 0 .3rem;
  background: linear-gradient(to right, """
    + _RAMP
    + """); }
"""
)

_TABS_AND_SORTING = """
  var tabs = document.querySelectorAll("nav.tabs button[data-board]");
  function show(board) {
    document.querySelectorAll("section.board").forEach(function (section) {
      section.hidden = section.getAttribute("data-board") !== board;
    });
    tabs.forEach(function (tab) {
      var chosen = tab.getAttribute("data-board") === board;
      tab.setAttribute("aria-selected", String(chosen));
      var fold = tab.closest("details");
      if (chosen && fold) { fold.open = true; }
    });
  }
  tabs.forEach(function (tab) {
    tab.addEventListener("click", function () { show(tab.getAttribute("data-board")); });
  });
  if (tabs.length) { show(tabs[0].getAttribute("data-board")); }
  function cellValue(row, column, numeric) {
    var text = row.cells[column].getAttribute("data-value");
    if (!numeric) { return text; }
    return text === "" ? Infinity : parseFloat(text);
  }
  document.querySelectorAll("table.ranking").forEach(function (table) {
    var headers = table.querySelectorAll("thead th");
    headers.forEach(function (header, column) {
      header.querySelector("button").addEventListener("click", function () {
        var ascending = header.getAttribute("aria-sort") !== "ascending";
        var numeric = header.getAttribute("data-type") === "number";
        headers.forEach(function (other) { other.removeAttribute("aria-sort"); });
        header.setAttribute("aria-sort", ascending ? "ascending" : "descending");
        var body = table.tBodies[0];
        var rows = Array.prototype.slice.call(body.rows);
        rows.sort(function (a, b) {
          var x = cellValue(a, column, numeric), y = cellValue(b, column, numeric);
          var order = numeric ? (x === y ? 0 : (x < y ? -1 : 1)) : x.localeCompare(y);
          return ascending ? order : -order;
        });
        rows.forEach(function (row) { body.appendChild(row); });
      });
    });
  });
"""

_VIEWER = (
    """
  var STOPS = ["""
    + _JS_STOPS
    + """], BACKGROUND = "#ffffff";
  function colour(distance, scale) {
    var t = Math.max(0, Math.min(1, distance / scale)) * (STOPS.length - 1);
    var i = Math.min(Math.floor(t), STOPS.length - 2), f = t - i, a = STOPS[i], b = STOPS[i + 1];
    return "rgb(" + [0, 1, 2].map(function (k) { return Math.round(a[k] + (b[k] - a[k]) * f); }).join(",") + ")";
  }
  function bytes(text) {
    var raw = atob(text), out = new Uint8Array(raw.length);
    for (var i = 0; i < raw.length; i++) { out[i] = raw.charCodeAt(i); }
    return new DataView(out.buffer);
  }
  function decode(cloud, scale) {
    var q = bytes(cloud.xyz), d = bytes(cloud.distance), n = cloud.count;
    var xyz = new Float64Array(3 * n), colours = new Array(n);
    for (var i = 0; i < n; i++) {
      for (var k = 0; k < 3; k++) { xyz[3 * i + k] = cloud.origin[k] + cloud.step * q.getInt16(6 * i + 2 * k, true); }
      colours[i] = colour(cloud.distance_step * d.getUint16(2 * i, true), scale);
    }
    return {n: n, xyz: xyz, colours: colours};
  }
  function centre(cloud) {
    var c = [0, 0, 0];
    for (var i = 0; i < cloud.n; i++) { for (var k = 0; k < 3; k++) { c[k] += cloud.xyz[3 * i + k] / cloud.n; } }
    var r = 1e-6;
    for (i = 0; i < cloud.n; i++) {
      var dx = cloud.xyz[3 * i] - c[0], dy = cloud.xyz[3 * i + 1] - c[1], dz = cloud.xyz[3 * i + 2] - c[2];
      r = Math.max(r, Math.sqrt(dx * dx + dy * dy + dz * dz));
    }
    return {c: c, r: r};
  }
  function multiply(a, b) {
    var out = [];
    for (var i = 0; i < 3; i++) {
      for (var j = 0; j < 3; j++) { out.push(a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j]); }
    }
    return out;
  }
  function setUp(root, data, scale) {
    var canvas = root.querySelector("canvas"), context = canvas.getContext("2d");
    var caption = root.querySelector("p.caption");
    var frames = data.frames.map(function (frame) {
      var truth = decode(frame.truth, scale), prediction = decode(frame.prediction, scale);
      return {meta: frame, truth: truth, prediction: prediction, middle: centre(truth)};
    });
    var state = {frame: 0, show: "both", yaw: 0, pitch: 0, zoom: 1, drag: null};
    function draw() {
      var frame = frames[state.frame], w = canvas.width, hgt = canvas.height;
      var cy = Math.cos(state.yaw), sy = Math.sin(state.yaw), cp = Math.cos(state.pitch), sp = Math.sin(state.pitch);
      var user = multiply([1, 0, 0, 0, cp, -sp, 0, sp, cp], [cy, 0, sy, 0, 1, 0, -sy, 0, cy]);
      var m = multiply(user, frame.meta.camera || [1, 0, 0, 0, 1, 0, 0, 0, 1]);
      var s = 0.45 * Math.min(w, hgt) / frame.middle.r * state.zoom, c = frame.middle.c, items = [];
      function add(cloud, kind) {
        for (var i = 0; i < cloud.n; i++) {
          var x = cloud.xyz[3 * i] - c[0], y = cloud.xyz[3 * i + 1] - c[1], z = cloud.xyz[3 * i + 2] - c[2];
          items.push([m[6] * x + m[7] * y + m[8] * z, w / 2 + s * (m[0] * x + m[1] * y + m[2] * z),
            hgt / 2 + s * (m[3] * x + m[4] * y + m[5] * z), cloud.colours[i], kind]);
        }
      }
      if (state.show !== "prediction") { add(frame.truth, 0); }
      if (state.show !== "truth") { add(frame.prediction, 1); }
      items.sort(function (a, b) { return b[0] - a[0]; });
      context.fillStyle = BACKGROUND;
      context.fillRect(0, 0, w, hgt);
      items.forEach(function (item) {
        context.fillStyle = item[3];
        if (item[4] === 0) {
          context.beginPath();
          context.arc(item[1], item[2], 1.8, 0, 2 * Math.PI);
          context.fill();
        } else {
          context.fillRect(item[1] - 1.5, item[2] - 1.5, 3, 3);
        }
      });
      var meta = frame.meta;
      caption.textContent = "Frame " + meta.frame_uid + ", session " + meta.session_id + ", view " + meta.view +
        ": Hausdorff " + meta.hausdorff_mm.toFixed(1) + " mm (" + meta.pick + "). Truth " + frame.truth.n + " of " +
        meta.points.truth + " points, prediction " + frame.prediction.n + " of " + meta.points.prediction + ".";
    }
    function press(selector, attribute, apply) {
      root.querySelectorAll(selector).forEach(function (button) {
        button.addEventListener("click", function () {
          root.querySelectorAll(selector).forEach(function (other) {
            other.setAttribute("aria-pressed", String(other === button));
          });
          apply(button.getAttribute(attribute));
          draw();
        });
      });
    }
    press("button[data-frame]", "data-frame", function (value) { state.frame = parseInt(value, 10); });
    press("button[data-show]", "data-show", function (value) { state.show = value; });
    canvas.addEventListener("mousedown", function (event) {
      state.drag = [event.clientX, event.clientY];
      event.preventDefault();
    });
    window.addEventListener("mousemove", function (event) {
      if (!state.drag) { return; }
      state.yaw += (event.clientX - state.drag[0]) * 0.01;
      state.pitch += (event.clientY - state.drag[1]) * 0.01;
      state.drag = [event.clientX, event.clientY];
      draw();
    });
    window.addEventListener("mouseup", function () { state.drag = null; });
    canvas.addEventListener("wheel", function (event) {
      event.preventDefault();
      state.zoom = Math.max(0.2, Math.min(20, state.zoom * Math.exp(-event.deltaY * 0.0015)));
      draw();
    }, {passive: false});
    canvas.addEventListener("dblclick", function () {
      state.yaw = 0; state.pitch = 0; state.zoom = 1;
      draw();
    });
    draw();
  }
  var stored = window.SOFTPROP_VIEWERS || {};
  document.querySelectorAll("figure.viewer").forEach(function (root) {
    var data = stored[root.getAttribute("data-viewer")];
    var scale = parseFloat(root.getAttribute("data-scale"));
    if (!data) {
      root.querySelector("p.caption").textContent = "Its data file (viewers/" + root.getAttribute("data-viewer") +
        ".js) is missing: render the page again.";
      return;
    }
    setUp(root, data, scale);
  });
"""
)

SCRIPT = '\n(function () {\n  "use strict";' + _TABS_AND_SORTING + _VIEWER + "})();\n"
