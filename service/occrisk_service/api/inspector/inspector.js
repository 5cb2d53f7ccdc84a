/* occrisk inspector: load a scenario, run it with POST /v1/risk, draw the answer.
 *
 * Plain JavaScript, no build step, no dependency: the service serves this file, and
 * the page works offline. Units are the API's: metres, radians, seconds.
 *
 * Two SVG panels, each in its own pixel coordinates (viewBox 640 x 480):
 * - the top view, world metres mapped with one scale on both axes (equal axes):
 *   grids as grey levels (white free, black occupied, unknown cells purple), each
 *   obstacle's mean shape and the 2-sigma ellipse of its centre, the robot's mean
 *   path (response belief.mean), its footprint at a few states, its 2-sigma position
 *   ellipses (belief.cov), and the sampled trajectories the response returned
 *   (monte_carlo.trajectories; those in collision in red, the first collision marked);
 * - per-step P(collision) against time on a log scale: each object's analytic value
 *   (with its kind), Monte Carlo with its Wilson 95% band, the whole-trajectory
 *   probabilities and the threshold.
 * Elements with a data-tip attribute show it on hover; those with data-state also
 * highlight that state in both panels.
 *
 * window.occriskInspector.render(request, response) draws a request and its response
 * without running anything (the browser test uses it for responses it makes up).
 */
(function () {
  "use strict";

  const SVG_NS = "http://www.w3.org/2000/svg";
  // This script is served at <root>inspector/inspector.js: the API is at <root>v1/.
  const ROOT = new URL("..", document.currentScript.src);
  const WIDTH = 640;
  const HEIGHT = 480;
  // Ellipses at Mahalanobis distance 2 (in two dimensions they hold 86% of the mass).
  const SIGMAS = 2;
  const FOOTPRINTS = 5;
  const COLOURS = ["#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf",
    "#bcbd22", "#7f7f7f"];
  const ROBOT = "#1f77b4";
  const HIT = "#d62728";
  const MISS = "#9bb7d4";
  const THRESHOLD = "#d62728";
  const UNKNOWN_RGB = [190, 160, 235];
  // The lowest decade of the log axis is never above this, nor below the floor.
  const LOG_TOP_FLOOR = 1e-3;
  const LOG_FLOOR = 1e-9;

  const current = { request: null, response: null, seed: null, top: null, prob: null };

  // ----------------------------------------------------------------- small helpers

  function $(id) {
    return document.getElementById(id);
  }

  function svgEl(tag, attrs, parent) {
    const node = document.createElementNS(SVG_NS, tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v !== undefined && v !== null) node.setAttribute(k, String(v));
    }
    if (parent) parent.appendChild(node);
    return node;
  }

  function htmlEl(tag, attrs, parent, text) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v !== undefined && v !== null) node.setAttribute(k, String(v));
    }
    if (text !== undefined) node.textContent = text;
    if (parent) parent.appendChild(node);
    return node;
  }

  function clear(node) {
    while (node.firstChild) node.removeChild(node.firstChild);
  }

  /** A number as shown: 4 significant digits, exponent notation below 1e-3. */
  function fmt(x) {
    if (x === null || x === undefined) return "–";
    if (typeof x !== "number" || !Number.isFinite(x)) return String(x);
    if (x === 0) return "0";
    const a = Math.abs(x);
    if (a >= 1e-3 && a < 1e5) return String(Number(x.toPrecision(4)));
    return x.toExponential(3).replace(/\.?0+e/, "e");
  }

  function fmtInterval(ci) {
    return ci ? `[${fmt(ci[0])}, ${fmt(ci[1])}]` : "";
  }

  /** Show x in node; its exact value (shortest round-trip digits) in data-value. */
  function setNumber(node, x, title) {
    node.textContent = fmt(x);
    node.dataset.value = x === null || x === undefined ? "" : String(x);
    if (title) node.title = title;
    else node.removeAttribute("title");
  }

  function locText(loc) {
    if (!Array.isArray(loc)) return loc === undefined || loc === null ? "" : String(loc);
    const parts = loc[0] === "body" ? loc.slice(1) : loc;
    let out = "";
    for (const p of parts) out += typeof p === "number" ? `[${p}]` : (out ? "." : "") + p;
    return out || (loc.length ? String(loc[0]) : "");
  }

  /** The method's name: the text before its first colon. */
  function shortMethod(method) {
    return method ? String(method).split(":")[0] : "";
  }

  /**
   * JSON with arrays of numbers (and of short rows of numbers) on one line, so that
   * a matrix or a grid's cells do not take a line per number.
   */
  function formatJson(value, indent) {
    indent = indent || "";
    const flat = (v) => v === null || typeof v !== "object";
    if (Array.isArray(value)) {
      if (value.every((v) => flat(v) || (Array.isArray(v) && v.every(flat)))) {
        return JSON.stringify(value);
      }
      const inner = indent + "  ";
      return "[\n" + value.map((v) => inner + formatJson(v, inner)).join(",\n") +
        "\n" + indent + "]";
    }
    if (value && typeof value === "object") {
      const keys = Object.keys(value);
      if (!keys.length) return "{}";
      const inner = indent + "  ";
      return "{\n" + keys.map((k) => inner + JSON.stringify(k) + ": " +
        formatJson(value[k], inner)).join(",\n") + "\n" + indent + "}";
    }
    return JSON.stringify(value);
  }

  /**
   * The offset of the first syntax error in JSON text (browsers' JSON.parse messages
   * do not all say where): a recursive-descent scan of RFC 8259's grammar.
   */
  function jsonErrorOffset(text) {
    let i = 0;
    const ws = () => { while (i < text.length && " \t\n\r".includes(text[i])) i++; };
    const fail = () => { throw i; };
    const lit = (word) => { if (text.startsWith(word, i)) i += word.length; else fail(); };
    const string = () => {
      i++;
      while (i < text.length && text[i] !== '"') {
        if (text.charCodeAt(i) < 0x20) fail();
        if (text[i] === "\\") {
          i++;
          if (text[i] === "u") {
            if (!/^[0-9a-fA-F]{4}$/.test(text.slice(i + 1, i + 5))) fail();
            i += 4;
          } else if (!'"\\/bfnrt'.includes(text[i] || "?")) fail();
        }
        i++;
      }
      if (i >= text.length) fail();
      i++;
    };
    const number = () => {
      const m = /^-?(0|[1-9]\d*)(\.\d+)?([eE][-+]?\d+)?/.exec(text.slice(i, i + 400));
      if (!m) fail();
      i += m[0].length;
    };
    const value = () => {
      ws();
      const c = text[i];
      if (c === "{") {
        i++; ws();
        if (text[i] === "}") { i++; return; }
        for (;;) {
          ws();
          if (text[i] !== '"') fail();
          string(); ws();
          if (text[i] !== ":") fail();
          i++; value(); ws();
          if (text[i] === ",") { i++; continue; }
          if (text[i] === "}") { i++; return; }
          fail();
        }
      } else if (c === "[") {
        i++; ws();
        if (text[i] === "]") { i++; return; }
        for (;;) {
          value(); ws();
          if (text[i] === ",") { i++; continue; }
          if (text[i] === "]") { i++; return; }
          fail();
        }
      } else if (c === '"') string();
      else if (c === "t") lit("true");
      else if (c === "f") lit("false");
      else if (c === "n") lit("null");
      else number();
    };
    try {
      value(); ws();
      return i < text.length ? i : null;
    } catch (at) {
      return typeof at === "number" ? at : null;
    }
  }

  /** JSON.parse's message, with the line and column of the problem. */
  function jsonProblem(text, error) {
    const msg = String(error && error.message ? error.message : error);
    const at = jsonErrorOffset(text);
    if (at === null) return msg;
    const before = text.slice(0, at).split("\n");
    return `line ${before.length}, column ${before[before.length - 1].length + 1}: ${msg}`;
  }

  // ---------------------------------------------------------------------- geometry

  function rotate(x, y, a) {
    const c = Math.cos(a);
    const s = Math.sin(a);
    return [c * x - s * y, s * x + c * y];
  }

  /** Eigen-decomposition of a symmetric 2 x 2 matrix: l1 >= l2 and the angle of l1's axis. */
  function eig2(cov) {
    const a = cov[0][0];
    const b = cov[0][1];
    const d = cov[1][1];
    const mid = (a + d) / 2;
    const r = Math.hypot((a - d) / 2, b);
    return { l1: Math.max(mid + r, 0), l2: Math.max(mid - r, 0), angle: 0.5 * Math.atan2(2 * b, a - d) };
  }

  /** Points of the ellipse (x - m)' C^-1 (x - m) = k^2 (a segment or a point when C is singular). */
  function ellipsePoints(mean, cov, k, n) {
    const e = eig2(cov);
    const a = k * Math.sqrt(e.l1);
    const b = k * Math.sqrt(e.l2);
    const out = [];
    for (let i = 0; i <= (n || 48); i++) {
      const t = (2 * Math.PI * i) / (n || 48);
      const [dx, dy] = rotate(a * Math.cos(t), b * Math.sin(t), e.angle);
      out.push([mean[0] + dx, mean[1] + dy]);
    }
    return out;
  }

  /** A shape at a pose: {circle: [x, y, r]} or {points: [[x, y], ...]} in world metres. */
  function placeShape(shape, x, y, heading) {
    if (!shape) return null;
    if (shape.type === "circle") return { circle: [x, y, shape.radius] };
    let body;
    if (shape.type === "rectangle") {
      const l = shape.length / 2;
      const w = shape.width / 2;
      body = [[l, w], [-l, w], [-l, -w], [l, -w]];
    } else if (shape.type === "polygon" && Array.isArray(shape.vertices)) {
      body = shape.vertices;
    } else {
      return null;
    }
    const a = heading + (shape.yaw || 0);
    return { points: body.map(([u, v]) => { const [p, q] = rotate(u, v, a); return [x + p, y + q]; }) };
  }

  /** The radius of the smallest disc about the body origin that holds the shape (m). */
  function shapeReach(shape) {
    if (!shape) return 0;
    if (shape.type === "circle") return shape.radius;
    if (shape.type === "rectangle") return Math.hypot(shape.length / 2, shape.width / 2);
    if (shape.type === "polygon" && Array.isArray(shape.vertices)) {
      return Math.max(0, ...shape.vertices.map(([u, v]) => Math.hypot(u, v)));
    }
    return 0;
  }

  /** An obstacle as drawn: at its centre at t = 0 (a track may give it as its first entry). */
  function atStart(o) {
    const track = o && o.motion && o.motion.type === "track" ? o.motion : null;
    return {
      ...o,
      mean: o.mean || (track && track.mean ? track.mean[0] : [0, 0]),
      cov: o.cov || (track && track.cov ? track.cov[0] : null),
    };
  }

  /** The obstacles and grids of a request, inline or in an inline world. */
  function worldOf(req) {
    const w = req && req.world && typeof req.world === "object" ? req.world : req || {};
    return {
      obstacles: Array.isArray(w.obstacles) ? w.obstacles.map(atStart) : [],
      grids: Array.isArray(w.grids) ? w.grids : [],
      ref: req && req.world && req.world.ref ? req.world.ref : null,
    };
  }

  /**
   * A grid's frame and cells. Cell k = j * width + i covers [i h, (i+1) h] x [j h, (j+1) h]
   * of the grid's frame (row 0 at the origin), turned by yaw about the origin.
   * p[k] is the cell's probability, NaN for an unknown (-1) ROS cell.
   */
  function gridInfo(g) {
    const origin = Array.isArray(g.origin) ? g.origin : [0, 0];
    const yaw = origin.length >= 3 ? origin[2] : g.yaw || 0;
    const n = g.width * g.height;
    const p = new Float64Array(n);
    let unknown = 0;
    const cells = Array.isArray(g.probabilities) ? g.probabilities : g.occupancy || [];
    const ros = !Array.isArray(g.probabilities);
    for (let k = 0; k < n; k++) {
      const v = cells[k];
      if (ros && v < 0) {
        p[k] = NaN;
        unknown++;
      } else {
        p[k] = ros ? v / 100 : v;
      }
    }
    return {
      id: g.id, x0: origin[0], y0: origin[1], yaw, h: g.resolution, cols: g.width,
      rows: g.height, p, ros, cells, unknown,
      unknownP: g.unknown_probability === undefined ? 0.5 : g.unknown_probability,
    };
  }

  function gridToWorld(gi, u, v) {
    const [dx, dy] = rotate(u, v, gi.yaw);
    return [gi.x0 + dx, gi.y0 + dy];
  }

  function gridCorners(gi) {
    const w = gi.cols * gi.h;
    const h = gi.rows * gi.h;
    return [[0, 0], [w, 0], [w, h], [0, h]].map(([u, v]) => gridToWorld(gi, u, v));
  }

  /** The cell (i, j) holding world point (x, y), or null. */
  function cellAt(gi, x, y) {
    const [u, v] = rotate(x - gi.x0, y - gi.y0, -gi.yaw);
    const i = Math.floor(u / gi.h);
    const j = Math.floor(v / gi.h);
    return i >= 0 && j >= 0 && i < gi.cols && j < gi.rows ? [i, j] : null;
  }

  /** The grid as a PNG data URL, image row 0 = the grid's top row (j = rows - 1). */
  function gridImage(gi) {
    const canvas = document.createElement("canvas");
    canvas.width = gi.cols;
    canvas.height = gi.rows;
    const ctx = canvas.getContext("2d");
    const img = ctx.createImageData(gi.cols, gi.rows);
    for (let j = 0; j < gi.rows; j++) {
      const row = gi.rows - 1 - j;
      for (let i = 0; i < gi.cols; i++) {
        const p = gi.p[j * gi.cols + i];
        const o = 4 * (row * gi.cols + i);
        if (Number.isNaN(p)) {
          img.data.set(UNKNOWN_RGB, o);
        } else {
          const grey = Math.round(255 * (1 - Math.min(Math.max(p, 0), 1)));
          img.data[o] = img.data[o + 1] = img.data[o + 2] = grey;
        }
        img.data[o + 3] = 255;
      }
    }
    ctx.putImageData(img, 0, 0);
    return canvas.toDataURL("image/png");
  }

  // ------------------------------------------------------------------------- axes

  /** A round step (1, 2 or 5 times a power of ten) of about `span / count`. */
  function niceStep(span, count) {
    const raw = span / Math.max(count, 1);
    if (!(raw > 0)) return 1;
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    return [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || 10 * mag;
  }

  /** About `count` round tick values covering [lo, hi]. */
  function ticks(lo, hi, count) {
    return stepTicks(lo, hi, niceStep(hi - lo, count));
  }

  /** The multiples of `step` in [lo, hi]. */
  function stepTicks(lo, hi, step) {
    const out = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) {
      out.push(Math.abs(v) < step * 1e-9 ? 0 : Number(v.toPrecision(12)));
    }
    return out;
  }

  function frame(svg, box, xLabel, yLabel) {
    svgEl("rect", { x: box.x, y: box.y, width: box.w, height: box.h, fill: "none",
      stroke: "#c0c7d0" }, svg);
    svgEl("text", { x: box.x + box.w / 2, y: HEIGHT - 6, "text-anchor": "middle" }, svg)
      .textContent = xLabel;
    const t = svgEl("text", { x: 12, y: box.y + box.h / 2, "text-anchor": "middle",
      transform: `rotate(-90 12 ${box.y + box.h / 2})` }, svg);
    t.textContent = yLabel;
  }

  function xTick(svg, box, px, label) {
    svgEl("line", { x1: px, x2: px, y1: box.y, y2: box.y + box.h, stroke: "#eef1f4" }, svg);
    svgEl("text", { x: px, y: box.y + box.h + 14, "text-anchor": "middle" }, svg).textContent = label;
  }

  function yTick(svg, box, py, label) {
    svgEl("line", { x1: box.x, x2: box.x + box.w, y1: py, y2: py, stroke: "#eef1f4" }, svg);
    svgEl("text", { x: box.x - 5, y: py + 4, "text-anchor": "end" }, svg).textContent = label;
  }

  function clipTo(svg, box, id) {
    const defs = svgEl("defs", {}, svg);
    const clip = svgEl("clipPath", { id }, defs);
    svgEl("rect", { x: box.x, y: box.y, width: box.w, height: box.h }, clip);
    return svgEl("g", { "clip-path": `url(#${id})` }, svg);
  }

  function legend(list, items) {
    clear(list);
    for (const it of items) {
      const li = htmlEl("li", {}, list);
      const sw = it.stroke || it.fill ? svgEl("svg", { viewBox: "0 0 22 10", "aria-hidden": "true" }, li) : null;
      if (!sw) {
        // a note, without a swatch
      } else if (it.fill) {
        svgEl("rect", { x: 1, y: 1, width: 20, height: 8, fill: it.fill,
          "fill-opacity": it.opacity === undefined ? 1 : it.opacity,
          stroke: it.stroke || "none" }, sw);
      } else {
        svgEl("line", { x1: 1, x2: 21, y1: 5, y2: 5, stroke: it.stroke, "stroke-width": it.width || 2,
          "stroke-dasharray": it.dash }, sw);
      }
      li.appendChild(document.createTextNode(it.label));
    }
  }

  function pointsAttr(view, pts) {
    return pts.map(([x, y]) => `${view.X(x).toFixed(2)},${view.Y(y).toFixed(2)}`).join(" ");
  }

  function drawShape(g, view, placed, attrs) {
    if (!placed) return null;
    if (placed.circle) {
      const [x, y, r] = placed.circle;
      return svgEl("circle", { cx: view.X(x), cy: view.Y(y), r: Math.max(r * view.s, 0.5),
        ...attrs }, g);
    }
    return svgEl("polygon", { points: pointsAttr(view, placed.points), ...attrs }, g);
  }

  // --------------------------------------------------------------------- top view

  function robotInfo(req, resp) {
    const robot = (req && req.robot) || {};
    const model = robot.motion && robot.motion.model;
    return {
      shape: robot.shape,
      heading: model === "unicycle" || model === "bicycle" ? 2 : null,
      means: resp.belief.mean,
      covs: resp.belief.cov.map((c) => [[c[0][0], c[0][1]], [c[1][0], c[1][1]]]),
    };
  }

  function sampledTrajectories(resp) {
    const mc = resp.monte_carlo;
    return mc && Array.isArray(mc.trajectories) ? mc.trajectories : [];
  }

  /** The world box (m) that holds everything drawn, padded. */
  function extent(req, resp) {
    const { obstacles, grids } = worldOf(req);
    const robot = robotInfo(req, resp);
    let x0 = Infinity;
    let x1 = -Infinity;
    let y0 = Infinity;
    let y1 = -Infinity;
    const add = (x, y, r) => {
      if (!Number.isFinite(x) || !Number.isFinite(y)) return;
      x0 = Math.min(x0, x - r);
      x1 = Math.max(x1, x + r);
      y0 = Math.min(y0, y - r);
      y1 = Math.max(y1, y + r);
    };
    for (const g of grids) for (const [x, y] of gridCorners(gridInfo(g))) add(x, y, 0);
    for (const o of obstacles) {
      const spread = o.cov ? SIGMAS * Math.sqrt(eig2(o.cov).l1) : 0;
      add(o.mean[0], o.mean[1], shapeReach(o.shape) + spread);
    }
    const reach = shapeReach(robot.shape);
    robot.means.forEach((m, t) => add(m[0], m[1], reach + SIGMAS * Math.sqrt(eig2(robot.covs[t]).l1)));
    for (const s of sampledTrajectories(resp)) for (const x of s.states) add(x[0], x[1], reach);
    if (!(x1 >= x0)) {
      x0 = y0 = -1;
      x1 = y1 = 1;
    }
    const size = Math.max(x1 - x0, y1 - y0, 1);
    const pad = 0.04 * size;
    x0 -= pad; x1 += pad; y0 -= pad; y1 += pad;
    return { x0, x1, y0, y1 };
  }

  /** World (m) to SVG pixels with one scale on both axes, the box centred in the plot. */
  function makeView(world, box) {
    const s = Math.min(box.w / (world.x1 - world.x0), box.h / (world.y1 - world.y0));
    const cx = (world.x0 + world.x1) / 2;
    const cy = (world.y0 + world.y1) / 2;
    const px = box.x + box.w / 2;
    const py = box.y + box.h / 2;
    return {
      s, box,
      X: (x) => px + s * (x - cx),
      Y: (y) => py - s * (y - cy),
      invX: (X) => cx + (X - px) / s,
      invY: (Y) => cy - (Y - py) / s,
    };
  }

  function poseTip(resp, robot, t) {
    const m = robot.means[t];
    const e = robot.covs[t];
    const heading = robot.heading === null ? "" : `, heading ${fmt(m[robot.heading])} rad`;
    return `t = ${fmt(resp.times[t])} s (state ${t})\nmean position (${fmt(m[0])}, ${fmt(m[1])}) m` +
      `${heading}\nposition σ: x ${fmt(Math.sqrt(e[0][0]))} m, y ${fmt(Math.sqrt(e[1][1]))} m`;
  }

  function drawTopView(svg, req, resp) {
    clear(svg);
    const { obstacles, grids, ref } = worldOf(req);
    const robot = robotInfo(req, resp);
    const box = { x: 52, y: 10, w: WIDTH - 62, h: HEIGHT - 48 };
    const view = makeView(extent(req, resp), box);
    frame(svg, box, "x (m)", "y (m)");
    const xr = [view.invX(box.x), view.invX(box.x + box.w)];
    const yr = [view.invY(box.y + box.h), view.invY(box.y)];
    // One tick step on both axes: equal axes look equal.
    const step = niceStep(Math.max(xr[1] - xr[0], yr[1] - yr[0]), 8);
    for (const v of stepTicks(xr[0], xr[1], step)) xTick(svg, box, view.X(v), fmt(v));
    for (const v of stepTicks(yr[0], yr[1], step)) yTick(svg, box, view.Y(v), fmt(v));
    svg.dataset.scale = String(view.s);
    const g = clipTo(svg, box, "top-clip");
    const infos = grids.map(gridInfo);
    infos.forEach((gi, k) => {
      const s = view.s * gi.h;
      const c = Math.cos(gi.yaw);
      const n = Math.sin(gi.yaw);
      // Image pixel (u, v), v down from the top row, to SVG pixels (see gridImage).
      const e = view.X(gi.x0) - s * n * gi.rows;
      const f = view.Y(gi.y0) - s * c * gi.rows;
      svgEl("image", { class: "grid-image", href: gridImage(gi), x: 0, y: 0, width: gi.cols,
        height: gi.rows, preserveAspectRatio: "none", "data-grid": gi.id,
        "data-unknown-cells": gi.unknown,
        transform: `matrix(${s * c} ${-s * n} ${s * n} ${s * c} ${e} ${f})` }, g);
      svgEl("polygon", { points: pointsAttr(view, gridCorners(gi)), fill: "none",
        stroke: COLOURS[(obstacles.length + k) % COLOURS.length], "stroke-width": 1 }, g);
    });
    obstacles.forEach((o, k) => {
      const colour = COLOURS[k % COLOURS.length];
      const cov = o.cov || [[0, 0], [0, 0]];
      const tip = `obstacle ${o.id}: ${o.shape && o.shape.type}, mean centre (${fmt(o.mean[0])}, ` +
        `${fmt(o.mean[1])}) m\ncentre σ: x ${fmt(Math.sqrt(cov[0][0]))} m, y ${fmt(Math.sqrt(cov[1][1]))} m` +
        ` (dashed: ${SIGMAS}σ ellipse of the centre)`;
      drawShape(g, view, placeShape(o.shape, o.mean[0], o.mean[1], 0), { fill: colour,
        "fill-opacity": 0.35, stroke: colour, "stroke-width": 1.5, "data-tip": tip,
        "data-obstacle": o.id });
      svgEl("polygon", { points: pointsAttr(view, ellipsePoints(o.mean, cov, SIGMAS)), fill: "none",
        stroke: colour, "stroke-dasharray": "4 3", "data-tip": tip }, g);
      svgEl("circle", { cx: view.X(o.mean[0]), cy: view.Y(o.mean[1]), r: 2, fill: colour }, g);
    });
    const ids = [...obstacles.map((o) => o.id), ...grids.map((gr) => gr.id)];
    const samples = sampledTrajectories(resp);
    const sampleLayer = svgEl("g", { id: "samples" }, g);
    const marks = [];
    samples.forEach((smp, k) => {
      const hit = smp.first_collision;
      const tip = hit
        ? `sample ${k}: first collision at t = ${fmt(hit.time)} s (state ${hit.state}) with ${hit.object}`
        : `sample ${k}: no collision`;
      svgEl("polyline", { points: pointsAttr(view, smp.states), fill: "none",
        stroke: hit ? HIT : MISS, "stroke-width": hit ? 1.2 : 0.8, "stroke-opacity": 0.8,
        class: hit ? "sample hit" : "sample miss", "data-tip": tip }, sampleLayer);
      if (hit && smp.states[hit.state]) marks.push([smp.states[hit.state], tip]);
    });
    robot.covs.forEach((c, t) => {
      svgEl("polygon", { points: pointsAttr(view, ellipsePoints(robot.means[t], c, SIGMAS)),
        fill: "none", stroke: ROBOT, "stroke-opacity": 0.45, "stroke-width": 0.8 }, g);
    });
    const T = robot.means.length - 1;
    const shown = new Set();
    for (let k = 0; k < FOOTPRINTS; k++) shown.add(Math.round((k * T) / Math.max(FOOTPRINTS - 1, 1)));
    for (const t of shown) {
      const m = robot.means[t];
      drawShape(g, view, placeShape(robot.shape, m[0], m[1], robot.heading === null ? 0 : m[robot.heading]),
        { fill: ROBOT, "fill-opacity": 0.12, stroke: ROBOT, "stroke-width": 1,
          "data-tip": poseTip(resp, robot, t), "data-state": t, class: "footprint" });
    }
    svgEl("polyline", { points: pointsAttr(view, robot.means), fill: "none", stroke: ROBOT,
      "stroke-width": 2, id: "mean-path" }, g);
    robot.means.forEach((m, t) => {
      svgEl("circle", { cx: view.X(m[0]), cy: view.Y(m[1]), r: t === 0 ? 4 : 2.5,
        fill: t === 0 ? "#fff" : ROBOT, stroke: ROBOT, "stroke-width": 1.2,
        "data-tip": poseTip(resp, robot, t), "data-state": t, class: "state" }, g);
    });
    for (const [[x, y], tip] of marks) {
      const X = view.X(x);
      const Y = view.Y(y);
      svgEl("path", { d: `M${X - 4},${Y - 4}L${X + 4},${Y + 4}M${X - 4},${Y + 4}L${X + 4},${Y - 4}`,
        stroke: HIT, "stroke-width": 2, class: "first-collision", "data-tip": tip }, g);
    }
    const cursor = svgEl("g", { id: "top-cursor" }, g);
    if (ref) {
      svgEl("text", { x: box.x + 8, y: box.y + 16 }, svg).textContent =
        `world ${ref}: stored by ref, its obstacles and grids are not drawn`;
    }
    current.top = { svg, view, infos, robot, cursor, ids };
    const items = [
      { stroke: ROBOT, label: "mean path (belief.mean), start hollow" },
      { fill: ROBOT, opacity: 0.12, stroke: ROBOT, label: `footprint at ${shown.size} states` },
      { stroke: ROBOT, width: 0.8, label: `${SIGMAS}σ position ellipses` },
    ];
    obstacles.forEach((o, k) => items.push({ fill: COLOURS[k % COLOURS.length], opacity: 0.35,
      label: `${o.id} (dashed: ${SIGMAS}σ of its centre)` }));
    if (grids.length) {
      items.push({ fill: "#000", label: "grid cells: grey = probability (white 0, black 1)" });
      if (infos.some((gi) => gi.unknown)) {
        items.push({ fill: `rgb(${UNKNOWN_RGB.join(",")})`, label: "unknown (-1) cells" });
      }
    }
    if (samples.length) {
      items.push({ stroke: MISS, label: `${samples.filter((s) => !s.first_collision).length} sampled, no collision` });
      items.push({ stroke: HIT, label: `${samples.filter((s) => s.first_collision).length} in collision (× first)` });
    }
    legend($("top-legend"), items);
  }

  function gridTip(x, y) {
    const top = current.top;
    if (!top) return null;
    for (let k = top.infos.length - 1; k >= 0; k--) {
      const gi = top.infos[k];
      const cell = cellAt(gi, x, y);
      if (!cell) continue;
      const idx = cell[1] * gi.cols + cell[0];
      const p = gi.p[idx];
      const value = Number.isNaN(p)
        ? `unknown (-1): p = ${fmt(gi.unknownP)} (unknown_probability)`
        : gi.ros ? `occupancy ${gi.cells[idx]}: p = ${fmt(p)}` : `p = ${fmt(p)}`;
      return `grid ${gi.id}, cell (${cell[0]}, ${cell[1]}), index ${idx}\n${value}\n` +
        `at (${fmt(x)}, ${fmt(y)}) m`;
    }
    return null;
  }

  // ------------------------------------------------------------- probability plot

  function objectsOf(resp) {
    return [
      ...(resp.obstacles || []).map((o) => ({ id: o.id, what: "obstacle", p: o.p_collision })),
      ...(resp.grids || []).map((g) => ({ id: g.id, what: "grid", p: g.p_collision })),
    ];
  }

  function drawProbPlot(svg, req, resp, threshold) {
    clear(svg);
    const times = resp.times;
    const objects = objectsOf(resp);
    const traj = resp.trajectory.p_collision;
    const samples = resp.monte_carlo ? resp.monte_carlo.samples : null;
    let lowest = Infinity;
    const see = (v) => { if (typeof v === "number" && v > 0 && v < lowest) lowest = v; };
    for (const o of objects) {
      (o.p.analytic || []).forEach(see);
      (o.p.analytic_lower_bound || []).forEach(see);
      (o.p.monte_carlo || []).forEach(see);
      (o.p.monte_carlo_ci95 || []).forEach((ci) => see(ci[0]));
    }
    [traj.upper_bound, traj.lower_bound, traj.monte_carlo, threshold].forEach(see);
    const low = Number.isFinite(lowest) ? Math.pow(10, Math.floor(Math.log10(lowest))) : 1e-6;
    const ymin = Math.min(Math.max(low, LOG_FLOOR), LOG_TOP_FLOOR);
    const box = { x: 56, y: 10, w: WIDTH - 56 - 118, h: HEIGHT - 48 };
    const t0 = times[0];
    const t1 = times.length > 1 ? times[times.length - 1] : t0 + 1;
    const X = (t) => box.x + (box.w * (t - t0)) / (t1 - t0);
    const lg = Math.log10(ymin);
    const Y = (p) => (p > ymin ? box.y + (box.h * Math.log10(p)) / lg : box.y + box.h);
    frame(svg, box, "time (s)", "P(collision) per state");
    for (const t of ticks(t0, t1, 8)) xTick(svg, box, X(t), fmt(t));
    const decades = -Math.round(lg);
    const every = Math.ceil(decades / 8);
    for (let d = 0; d <= decades; d += every) yTick(svg, box, Y(Math.pow(10, -d)), d ? `1e-${d}` : "1");
    const g = clipTo(svg, box, "prob-clip");
    const items = [];
    const tipHead = (t) => `t = ${fmt(times[t])} s (state ${t})`;

    // The whole-trajectory numbers, as horizontal lines labelled on the right.
    const labels = [];
    const hline = (value, attrs, label, tip) => {
      if (typeof value !== "number") return;
      svgEl("line", { x1: box.x, x2: box.x + box.w, y1: Y(value), y2: Y(value), ...attrs }, g);
      svgEl("line", { x1: box.x, x2: box.x + box.w, y1: Y(value), y2: Y(value), stroke: "transparent",
        "stroke-width": 8, "pointer-events": "stroke", "data-tip": tip }, g);
      labels.push({ y: Y(value), text: `${label} ${fmt(value)}`, fill: attrs.stroke });
    };
    if (traj.monte_carlo_ci95 && typeof traj.monte_carlo === "number") {
      const [lo, hi] = traj.monte_carlo_ci95;
      svgEl("rect", { x: box.x, width: box.w, y: Y(hi), height: Math.max(Y(lo) - Y(hi), 0.5),
        fill: "#000", "fill-opacity": 0.07 }, g);
    }
    hline(traj.monte_carlo, { stroke: "#222", "stroke-width": 1.5 }, "traj MC",
      `whole trajectory, Monte Carlo estimate: ${fmt(traj.monte_carlo)}\n95% ${fmtInterval(traj.monte_carlo_ci95)}` +
      (samples ? `, ${samples} samples` : ""));
    hline(traj.upper_bound, { stroke: "#222", "stroke-dasharray": "6 3" }, "traj ≤",
      `whole trajectory, analytic upper bound: ${fmt(traj.upper_bound)}\n${shortMethod(traj.upper_bound_method)}`);
    hline(traj.lower_bound, { stroke: "#222", "stroke-dasharray": "1 3" }, "traj ≥",
      `whole trajectory, analytic lower bound: ${fmt(traj.lower_bound)}\n${shortMethod(traj.lower_bound_method)}`);
    hline(threshold, { stroke: THRESHOLD, "stroke-width": 1.5, "stroke-dasharray": "8 4" }, "threshold",
      `threshold: ${fmt(threshold)}`);
    // Right-hand labels, pushed apart so that none overlaps the next.
    labels.sort((a, b) => a.y - b.y);
    let last = -Infinity;
    for (const l of labels) {
      const y = Math.max(l.y + 4, last + 12);
      last = y;
      svgEl("text", { x: box.x + box.w + 4, y, fill: l.fill }, svg).textContent = l.text;
    }

    objects.forEach((o, k) => {
      const colour = COLOURS[k % COLOURS.length];
      const p = o.p;
      const line = (values, attrs) => svgEl("polyline", { points: values.map((v, t) =>
        `${X(times[t]).toFixed(2)},${Y(v).toFixed(2)}`).join(" "), fill: "none", stroke: colour, ...attrs }, g);
      if (p.monte_carlo_ci95) {
        const upper = p.monte_carlo_ci95.map((ci, t) => `${X(times[t]).toFixed(2)},${Y(ci[1]).toFixed(2)}`);
        const lower = p.monte_carlo_ci95.map((ci, t) => `${X(times[t]).toFixed(2)},${Y(ci[0]).toFixed(2)}`);
        svgEl("polygon", { points: [...upper, ...lower.reverse()].join(" "), fill: colour,
          "fill-opacity": 0.15, stroke: "none" }, g);
      }
      if (p.analytic_lower_bound) line(p.analytic_lower_bound, { "stroke-dasharray": "1 3" });
      if (p.monte_carlo) line(p.monte_carlo, { "stroke-dasharray": "5 3", "stroke-width": 1.5 });
      line(p.analytic, { "stroke-width": 1.8 });
      // One tip per object and state, on each of its markers: all its numbers there.
      const tip = (t) => {
        let text = `${tipHead(t)}\n${o.what} ${o.id}\nanalytic, ${p.analytic_kind}: P = ${fmt(p.analytic[t])}`;
        if (p.analytic_lower_bound) text += `\nanalytic lower bound: P = ${fmt(p.analytic_lower_bound[t])}`;
        if (p.monte_carlo) {
          text += `\nMonte Carlo estimate: P = ${fmt(p.monte_carlo[t])}, 95% ` +
            fmtInterval(p.monte_carlo_ci95 && p.monte_carlo_ci95[t]) +
            (samples ? ` (${samples} trajectories)` : "");
        }
        return `${text}\n${shortMethod(p.analytic_method)}`;
      };
      const marker = (v, t, kind, square) => {
        const attrs = { fill: v > ymin ? colour : "#fff", stroke: colour, "stroke-width": 1.2,
          "data-tip": tip(t), "data-state": t, "data-object": o.id, "data-kind": kind,
          "data-value": String(v), class: "point" };
        if (square) {
          svgEl("rect", { x: X(times[t]) - 3, y: Y(v) - 3, width: 6, height: 6, ...attrs }, g);
        } else {
          svgEl("circle", { cx: X(times[t]), cy: Y(v), r: 3.2, ...attrs }, g);
        }
      };
      if (p.monte_carlo) p.monte_carlo.forEach((v, t) => marker(v, t, "monte_carlo", true));
      p.analytic.forEach((v, t) => marker(v, t, `analytic ${p.analytic_kind}`, false));
      items.push({ stroke: colour, label: `${o.id} analytic (${p.analytic_kind})` });
      if (p.analytic_lower_bound) items.push({ stroke: colour, dash: "1 3", label: `${o.id} analytic lower bound` });
      if (p.monte_carlo) items.push({ stroke: colour, dash: "5 3", label: `${o.id} Monte Carlo, 95% band` });
    });
    const cursor = svgEl("g", { id: "prob-cursor" }, g);
    current.prob = { svg, X, box, cursor };
    items.push({ stroke: "#222", label: "trajectory: MC (band 95%)" });
    items.push({ stroke: "#222", dash: "6 3", label: "trajectory upper bound" });
    items.push({ stroke: "#222", dash: "1 3", label: "trajectory lower bound" });
    items.push({ stroke: THRESHOLD, dash: "8 4", label: "threshold" });
    items.push({ label: `hollow on the bottom axis: ≤ ${fmt(ymin)}, or 0` });
    legend($("prob-legend"), items);
  }

  /** Mark state t in both panels (null: none). */
  function highlight(t) {
    const top = current.top;
    const prob = current.prob;
    if (top) clear(top.cursor);
    if (prob) clear(prob.cursor);
    if (t === null || !top || !current.response || !top.robot.means[t]) return;
    const m = top.robot.means[t];
    drawShape(top.cursor, top.view, placeShape(top.robot.shape, m[0], m[1],
      top.robot.heading === null ? 0 : m[top.robot.heading]), { fill: "none", stroke: "#111",
      "stroke-width": 2 });
    svgEl("polygon", { points: pointsAttr(top.view, ellipsePoints(m, top.robot.covs[t], SIGMAS)),
      fill: "none", stroke: "#111", "stroke-width": 1.5 }, top.cursor);
    if (prob) {
      const x = prob.X(current.response.times[t]);
      svgEl("line", { x1: x, x2: x, y1: prob.box.y, y2: prob.box.y + prob.box.h, stroke: "#111",
        "stroke-opacity": 0.35 }, prob.cursor);
    }
  }

  // ------------------------------------------------------------- text and tables

  function showSummary(resp, threshold) {
    const p = resp.trajectory.p_collision;
    const mc = resp.monte_carlo;
    setNumber($("traj-mc"), p.monte_carlo === undefined ? null : p.monte_carlo);
    if (p.monte_carlo === null || p.monte_carlo === undefined) {
      $("traj-mc").textContent = "– (no Monte Carlo: add \"monte_carlo\": {\"samples\": N})";
    }
    $("traj-mc-ci").textContent = p.monte_carlo_ci95 ? `95% ${fmtInterval(p.monte_carlo_ci95)}` : "";
    $("traj-mc-ci").dataset.value = p.monte_carlo_ci95 ? JSON.stringify(p.monte_carlo_ci95) : "";
    setNumber($("traj-mc-upper"), p.monte_carlo_upper_bound === undefined ? null : p.monte_carlo_upper_bound);
    setNumber($("traj-upper-bound"), p.upper_bound, p.upper_bound_method);
    setNumber($("traj-lower-bound"), p.lower_bound === undefined ? null : p.lower_bound, p.lower_bound_method);
    setNumber($("traj-decision"), p.decision.value, p.decision.method);
    $("traj-decision-source").textContent = `(${p.decision.source})`;
    const verdict = $("traj-verdict");
    const over = p.decision.value > threshold;
    verdict.textContent = over
      ? `above the threshold ${fmt(threshold)}: too risky`
      : `at or below the threshold ${fmt(threshold)}: within budget`;
    verdict.className = over ? "bad" : "ok";
    $("mc-run").textContent = mc
      ? `${mc.samples} sampled trajectories, seed ${current.seed === null ? mc.seed : current.seed}, ` +
        `${mc.fcl_queries} FCL queries`
      : "none";
    $("belief-method").textContent = resp.belief.method === "exact"
      ? "exact Gaussian (linear model)"
      : `${resp.belief.method} (first-order) Gaussian: the analytic numbers are for it; ` +
        "the Monte Carlo samples the true distribution";
  }

  function showWarnings(resp) {
    const list = $("warnings");
    clear(list);
    const warnings = Array.isArray(resp.warnings) ? resp.warnings : [];
    if (!warnings.length) {
      htmlEl("li", { class: "muted" }, list, "no warnings");
      return;
    }
    for (const w of warnings) {
      const li = htmlEl("li", { class: "warning" }, list);
      htmlEl("code", {}, li, w.code || "warning");
      li.appendChild(document.createTextNode(" " + (w.msg || "")));
      const where = locText(w.loc);
      if (where) htmlEl("span", { class: "muted" }, li, ` (at ${where})`);
    }
  }

  function numberCell(row, x) {
    const td = htmlEl("td", {}, row, fmt(x));
    td.dataset.value = x === null || x === undefined ? "" : String(x);
    return td;
  }

  function peak(values, times) {
    let best = -1;
    values.forEach((v, t) => { if (best < 0 || v > values[best]) best = t; });
    return best < 0 ? null : { value: values[best], time: times[best] };
  }

  function showTables(resp) {
    const objects = objectsOf(resp);
    const table = $("objects");
    clear(table);
    const head = htmlEl("tr", {}, htmlEl("thead", {}, table));
    for (const h of ["object", "analytic kind", "peak analytic", "at (s)", "peak MC", "at (s)"]) {
      htmlEl("th", {}, head, h);
    }
    const body = htmlEl("tbody", {}, table);
    for (const o of objects) {
      const row = htmlEl("tr", { "data-object": o.id }, body);
      htmlEl("td", {}, row, `${o.what} ${o.id}`);
      htmlEl("td", { title: o.p.analytic_method }, row, o.p.analytic_kind);
      const a = peak(o.p.analytic, resp.times);
      const m = o.p.monte_carlo ? peak(o.p.monte_carlo, resp.times) : null;
      numberCell(row, a && a.value);
      numberCell(row, a && a.time);
      numberCell(row, m && m.value);
      numberCell(row, m && m.time);
    }
    const steps = $("steps");
    clear(steps);
    const h = htmlEl("tr", {}, htmlEl("thead", {}, steps));
    htmlEl("th", {}, h, "state");
    htmlEl("th", {}, h, "time (s)");
    for (const o of objects) {
      htmlEl("th", {}, h, `${o.id} analytic (${o.p.analytic_kind})`);
      if (o.p.monte_carlo) {
        htmlEl("th", {}, h, `${o.id} MC`);
        htmlEl("th", {}, h, `${o.id} MC 95%`);
      }
    }
    const rows = htmlEl("tbody", {}, steps);
    resp.times.forEach((time, t) => {
      const row = htmlEl("tr", { "data-state": t }, rows);
      htmlEl("td", {}, row, String(t));
      numberCell(row, time);
      for (const o of objects) {
        numberCell(row, o.p.analytic[t]).dataset.field = `${o.id}.analytic`;
        if (o.p.monte_carlo) {
          numberCell(row, o.p.monte_carlo[t]).dataset.field = `${o.id}.monte_carlo`;
          const ci = o.p.monte_carlo_ci95 ? o.p.monte_carlo_ci95[t] : null;
          htmlEl("td", { "data-field": `${o.id}.monte_carlo_ci95` }, row, fmtInterval(ci));
        }
      }
    });
  }

  // ----------------------------------------------------------------- status, errors

  function setStatus(text) {
    $("status").textContent = text;
  }

  function hideErrors() {
    const box = $("errors");
    box.hidden = true;
    clear(box);
  }

  /** Show a problem: a title and error items {loc, msg, type}. */
  function showErrors(title, items) {
    const box = $("errors");
    clear(box);
    htmlEl("strong", {}, box, title);
    const list = htmlEl("ul", {}, box);
    for (const it of items || []) {
      const li = htmlEl("li", {}, list);
      const where = locText(it.loc);
      if (where) {
        htmlEl("code", {}, li, where);
        li.appendChild(document.createTextNode(": "));
      }
      li.appendChild(document.createTextNode(it.msg || ""));
      if (it.type) htmlEl("span", { class: "muted" }, li, ` (${it.type})`);
    }
    box.hidden = false;
  }

  function showHttpError(res, data, text) {
    const title = `The service answered HTTP ${res.status}${res.statusText ? " " + res.statusText : ""}`;
    if (data && Array.isArray(data.detail)) {
      const items = data.detail.map((d) => ({ loc: d.loc, msg: d.msg, type: d.type }));
      if (res.status === 401) items.push({ msg: "enter one of the service's API keys in the API key field" });
      const retry = res.headers.get("retry-after");
      if (retry) items.push({ msg: `the service asks to retry after ${retry} s` });
      showErrors(title, items);
    } else {
      showErrors(title, [{ msg: (text || "(empty body)").slice(0, 500) }]);
    }
  }

  // ----------------------------------------------------------------------- actions

  function threshold() {
    const input = $("threshold");
    const v = Number(input.value);
    const ok = input.value.trim() !== "" && Number.isFinite(v) && v >= 0 && v <= 1;
    input.setCustomValidity(ok ? "" : "the threshold is a probability in [0, 1]");
    return ok ? v : null;
  }

  /** Draw a request and its /v1/risk response. `text` is the response as received. */
  function render(request, response, text) {
    hideErrors();
    current.request = request;
    current.response = response;
    // Seeds reach 2^63: JavaScript numbers hold integers exactly only to 2^53.
    const seed = text ? /"samples":\s*\d+,\s*"seed":\s*(\d+)/.exec(text) : null;
    current.seed = seed ? seed[1] : null;
    const th = threshold();
    drawTopView($("top-view"), request, response);
    drawProbPlot($("prob-plot"), request, response, th === null ? 0.01 : th);
    showSummary(response, th === null ? 0.01 : th);
    showWarnings(response);
    showTables(response);
    document.body.dataset.rendered = String(Number(document.body.dataset.rendered || 0) + 1);
  }

  async function run() {
    hideErrors();
    const text = $("body").value;
    let request;
    try {
      request = JSON.parse(text);
    } catch (e) {
      showErrors("The scenario is not valid JSON", [{ msg: jsonProblem(text, e) }]);
      setStatus("not run");
      return;
    }
    if (!request || typeof request !== "object" || Array.isArray(request)) {
      showErrors("The scenario must be a JSON object (a POST /v1/risk body)", []);
      setStatus("not run");
      return;
    }
    const headers = { "content-type": "application/json" };
    const key = $("api-key").value.trim();
    if (key) headers.authorization = `Bearer ${key}`;
    const button = $("run");
    button.disabled = true;
    setStatus("running…");
    const start = performance.now();
    let res;
    let body;
    try {
      // The text as typed: JSON.parse would round seeds above 2^53.
      res = await fetch(new URL("v1/risk", ROOT), { method: "POST", headers, body: text });
      body = await res.text();
    } catch (e) {
      showErrors("Could not reach the service", [{ msg: String(e) }]);
      setStatus("failed");
      return;
    } finally {
      button.disabled = false;
    }
    const seconds = ((performance.now() - start) / 1000).toFixed(2);
    let data = null;
    try {
      data = JSON.parse(body);
    } catch (e) {
      data = null;
    }
    if (!res.ok || !data) {
      showHttpError(res, data, body);
      setStatus(`HTTP ${res.status} in ${seconds} s`);
      return;
    }
    render(request, data, body);
    setStatus(`HTTP ${res.status} in ${seconds} s`);
  }

  function setBody(text) {
    $("body").value = text;
    hideErrors();
  }

  async function loadExample(name) {
    if (!name) return;
    setStatus(`loading example ${name}…`);
    try {
      const res = await fetch(new URL(`inspector/examples/${encodeURIComponent(name)}`, ROOT));
      const text = await res.text();
      if (!res.ok) {
        showHttpError(res, JSON.parse(text), text);
        setStatus("failed");
        return;
      }
      setBody(formatJson(JSON.parse(text)));
      setStatus(`example ${name} loaded: Run to evaluate it`);
    } catch (e) {
      showErrors(`Could not load example ${name}`, [{ msg: String(e) }]);
      setStatus("failed");
    }
  }

  async function listExamples() {
    const select = $("example");
    try {
      const res = await fetch(new URL("inspector/examples", ROOT));
      const data = await res.json();
      for (const e of data.examples || []) {
        htmlEl("option", { value: e.name }, select, `${e.name}: ${e.summary}`);
      }
    } catch (e) {
      showErrors("Could not list the examples", [{ msg: String(e) }]);
    }
    select.dataset.ready = "true";
    const wanted = new URLSearchParams(location.search).get("example");
    if (wanted) {
      select.value = wanted;
      await loadExample(wanted);
    }
  }

  function openFile(file) {
    if (!file) return;
    const reader = new FileReader();
    reader.onload = () => {
      setBody(String(reader.result));
      setStatus(`${file.name} loaded: Run to evaluate it`);
    };
    reader.onerror = () => showErrors(`Could not read ${file.name}`, [{ msg: String(reader.error) }]);
    reader.readAsText(file);
  }

  function formatBody() {
    const text = $("body").value;
    try {
      setBody(formatJson(JSON.parse(text)));
    } catch (e) {
      showErrors("The scenario is not valid JSON", [{ msg: jsonProblem(text, e) }]);
    }
  }

  // ---------------------------------------------------------------------- tooltip

  function showTip(text, event) {
    const tip = $("tooltip");
    tip.textContent = text;
    tip.hidden = false;
    const pad = 14;
    const w = tip.offsetWidth;
    const h = tip.offsetHeight;
    let x = event.clientX + pad;
    let y = event.clientY + pad;
    if (x + w > window.innerWidth) x = Math.max(0, event.clientX - pad - w);
    if (y + h > window.innerHeight) y = Math.max(0, event.clientY - pad - h);
    tip.style.left = `${x}px`;
    tip.style.top = `${y}px`;
  }

  function hideTip() {
    $("tooltip").hidden = true;
    highlight(null);
  }

  function onPointer(event) {
    const target = event.target.closest ? event.target.closest("[data-tip]") : null;
    if (target) {
      showTip(target.dataset.tip, event);
      highlight(target.dataset.state === undefined ? null : Number(target.dataset.state));
      return;
    }
    highlight(null);
    const top = current.top;
    if (top && event.currentTarget === top.svg) {
      const pt = top.svg.createSVGPoint();
      pt.x = event.clientX;
      pt.y = event.clientY;
      const q = pt.matrixTransform(top.svg.getScreenCTM().inverse());
      const tip = gridTip(top.view.invX(q.x), top.view.invY(q.y));
      if (tip) {
        showTip(tip, event);
        return;
      }
    }
    $("tooltip").hidden = true;
  }

  // ------------------------------------------------------------------------ wiring

  function start() {
    $("run").addEventListener("click", run);
    $("format").addEventListener("click", formatBody);
    $("example").addEventListener("change", (e) => loadExample(e.target.value));
    $("file").addEventListener("change", (e) => openFile(e.target.files[0]));
    $("body").addEventListener("keydown", (e) => {
      if (e.key === "Enter" && (e.ctrlKey || e.metaKey)) run();
    });
    $("threshold").addEventListener("input", () => {
      const th = threshold();
      if (th !== null && current.response) {
        drawProbPlot($("prob-plot"), current.request, current.response, th);
        showSummary(current.response, th);
      }
    });
    for (const id of ["top-view", "prob-plot"]) {
      $(id).addEventListener("pointermove", onPointer);
      $(id).addEventListener("pointerleave", hideTip);
    }
    listExamples();
  }

  window.occriskInspector = { render, formatJson, fmt };
  start();
})();
