"use strict";
// Everything here is drawn from the /events stream (one JSON frame per server-sent event, see
// docs/api.md "HTTP"); nothing is fetched from anywhere else.
const VEHICLE = { length: 0.85, width: 0.58 };
const INK = "#1e1e1e", SEGMENT = "#969696", BIT1 = "#ff8c00", BIT0 = "#464646",
  STATION = "#006ec8", DOCK = "#00963c", VEH = "#5a288c", RING = "#787878";
const views = [];           // per scanner: {canvas, caption, view: {cx, cy, mpp}|null}
let frame = null;

function reflectivityColour(r) {
  const stops = [[0, [40, 40, 120]], [0.35, [30, 140, 160]], [0.7, [240, 160, 30]], [1, [210, 20, 20]]];
  const t = r / 255;
  for (let i = 1; i < stops.length; i++) {
    const [t0, a] = stops[i - 1], [t1, b] = stops[i];
    if (t <= t1) {
      const f = Math.min(1, Math.max(0, (t - t0) / (t1 - t0)));
      return `rgb(${a.map((x, k) => Math.round(x + f * (b[k] - x))).join(",")})`;
    }
  }
  return "rgb(210,20,20)";
}

function esc(s) {
  return String(s).replace(/[&<>"']/g, c => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
}

function ensureViews(n) {
  const box = document.getElementById("views");
  while (views.length < n) {
    const div = document.createElement("div");
    div.className = "view";
    const canvas = document.createElement("canvas");
    const caption = document.createElement("div");
    caption.className = "caption";
    div.append(canvas, caption);
    box.append(div);
    const v = { canvas, caption, view: null };
    attachPanZoom(v);
    views.push(v);
  }
}

function attachPanZoom(v) {
  let drag = null;
  v.canvas.addEventListener("mousedown", e => { drag = { x: e.clientX, y: e.clientY }; v.canvas.style.cursor = "grabbing"; });
  window.addEventListener("mouseup", () => { drag = null; v.canvas.style.cursor = "grab"; });
  window.addEventListener("mousemove", e => {
    if (!drag || !v.view) return;
    v.view.cx -= (e.clientX - drag.x) * v.view.mpp;
    v.view.cy += (e.clientY - drag.y) * v.view.mpp;
    drag = { x: e.clientX, y: e.clientY };
    redraw();
  });
  v.canvas.addEventListener("wheel", e => {
    if (!v.view) return;
    e.preventDefault();
    const r = v.canvas.getBoundingClientRect();
    const before = toWorld(v, e.clientX - r.left, e.clientY - r.top);
    v.view.mpp *= Math.exp(e.deltaY * 0.001);
    v.view.mpp = Math.min(0.1, Math.max(1e-4, v.view.mpp));
    const after = toWorld(v, e.clientX - r.left, e.clientY - r.top);
    v.view.cx += before[0] - after[0];
    v.view.cy += before[1] - after[1];
    redraw();
  }, { passive: false });
  v.canvas.addEventListener("dblclick", () => { v.view = null; redraw(); });
}

function toWorld(v, px, py) {
  const w = v.canvas.clientWidth, h = v.canvas.clientHeight;
  return [v.view.cx + (px - w / 2) * v.view.mpp, v.view.cy - (py - h / 2) * v.view.mpp];
}

// The first view of a scanner holds the vehicle, the coded faces and the stations.
function fitView(v, scan) {
  const xs = [-VEHICLE.length, VEHICLE.length], ys = [-VEHICLE.length, VEHICLE.length];
  for (const f of scan.coded_faces) { xs.push(f.from[0], f.to[0]); ys.push(f.from[1], f.to[1]); }
  for (const s of scan.detect.stations) { xs.push(s.pose.x, s.dock_filtered.x); ys.push(s.pose.y, s.dock_filtered.y); }
  const pad = 0.6;
  const [x0, x1, y0, y1] = [Math.min(...xs) - pad, Math.max(...xs) + pad, Math.min(...ys) - pad, Math.max(...ys) + pad];
  const w = Math.max(1, v.canvas.clientWidth), h = Math.max(1, v.canvas.clientHeight);
  v.view = { cx: (x0 + x1) / 2, cy: (y0 + y1) / 2, mpp: Math.max((x1 - x0) / w, (y1 - y0) / h) };
}

function pose(p) { return { x: p.x, y: p.y, c: Math.cos(p.yaw), s: Math.sin(p.yaw) }; }
function apply(p, x, y) { return [p.x + p.c * x - p.s * y, p.y + p.s * x + p.c * y]; }

function drawScan(v, scan) {
  const cv = v.canvas, dpr = window.devicePixelRatio || 1;
  const w = cv.clientWidth, h = cv.clientHeight;
  if (cv.width !== Math.round(w * dpr) || cv.height !== Math.round(h * dpr)) {
    cv.width = Math.round(w * dpr); cv.height = Math.round(h * dpr);
  }
  const g = cv.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.fillStyle = "#fff"; g.fillRect(0, 0, w, h);
  if (!scan) return;
  if (!v.view) fitView(v, scan);
  const { cx, cy, mpp } = v.view;
  const X = x => w / 2 + (x - cx) / mpp, Y = y => h / 2 - (y - cy) / mpp;
  const line = (pts, colour, width, dash) => {
    g.beginPath(); g.strokeStyle = colour; g.lineWidth = width; g.setLineDash(dash || []);
    pts.forEach(([x, y], i) => i ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y)));
    g.stroke(); g.setLineDash([]);
  };
  const outline = p => {
    const hx = VEHICLE.length / 2, hy = VEHICLE.width / 2;
    return [[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]].map(([x, y]) => apply(p, x, y));
  };
  const here = pose({ x: 0, y: 0, yaw: 0 });
  line(outline(here), VEH, 2); line([apply(here, 0, 0), apply(here, VEHICLE.length / 2, 0)], VEH, 2);
  for (const s of scan.detect.stations) {
    const d = pose(s.dock_filtered);
    line(outline(d), DOCK, 2, [6, 4]); line([apply(d, 0, 0), apply(d, VEHICLE.length / 2, 0)], DOCK, 2, [6, 4]);
  }
  for (const s of scan.straight_segments) line([s.from, s.to], SEGMENT, 1);
  // Bits: each sub-face as a bar beside the face, on the scanner's side.
  const off = 6 * mpp, [ox, oy] = scan.scanner_origin;
  for (const f of scan.coded_faces) {
    const dx = f.to[0] - f.from[0], dy = f.to[1] - f.from[1], len = Math.hypot(dx, dy);
    if (len < 1e-9) continue;
    let nx = -dy / len, ny = dx / len;
    if (nx * (ox - f.from[0]) + ny * (oy - f.from[1]) < 0) { nx = -nx; ny = -ny; }
    for (let k = 0; k + 1 < f.subfaces.length; k++) {
      const a = f.subfaces[k], b = f.subfaces[k + 1];
      g.globalAlpha = 0.75;
      line([[a[0] + nx * off, a[1] + ny * off], [b[0] + nx * off, b[1] + ny * off]], f.bits[k] === "1" ? BIT1 : BIT0, 5);
      g.globalAlpha = 1;
    }
    const mx = (f.from[0] + f.to[0]) / 2 + nx * off * 4, my = (f.from[1] + f.to[1]) / 2 + ny * off * 4;
    g.fillStyle = INK; g.font = "12px sans-serif"; g.textAlign = "center"; g.textBaseline = "middle";
    g.fillText(`${f.bits} = ${f.code}`, X(mx), Y(my));
  }
  const p = scan.points;
  for (let i = 0; i + 3 < p.length; i += 4) {
    const x = X(p[i] / 1000), y = Y(p[i + 1] / 1000);
    if (x < -3 || y < -3 || x > w + 3 || y > h + 3) continue;
    if (p[i + 3]) { g.strokeStyle = RING; g.lineWidth = 0.5; g.beginPath(); g.arc(x, y, 4, 0, 2 * Math.PI); g.stroke(); }
    g.fillStyle = reflectivityColour(p[i + 2]);
    g.beginPath(); g.arc(x, y, 2, 0, 2 * Math.PI); g.fill();
  }
  for (const m of scan.models) for (const mk of m.markers) for (const f of mk.faces) line([f.from, f.to], STATION, 2, [5, 3]);
  for (const m of scan.detect.markers) {
    const [x, y] = [X(m.x), Y(m.y)];
    line([[m.x - 4 * mpp, m.y - 4 * mpp], [m.x + 4 * mpp, m.y + 4 * mpp]], INK, 1.5);
    line([[m.x - 4 * mpp, m.y + 4 * mpp], [m.x + 4 * mpp, m.y - 4 * mpp]], INK, 1.5);
    g.fillStyle = INK; g.textAlign = "left"; g.fillText(m.marker, x + 6, y - 8);
  }
  const axis = 40 * mpp;
  for (const s of scan.detect.stations) {
    const st = pose(s.pose), d = pose(s.dock_filtered);
    line([apply(st, 0, 0), apply(st, axis, 0)], STATION, 2);
    line([apply(st, 0, 0), apply(st, 0, axis * 0.6)], STATION, 2);
    line([apply(d, 0, 0), apply(d, axis, 0)], DOCK, 2);
    const [lx, ly] = apply(st, 0, -axis * 0.5);
    g.fillStyle = STATION; g.textAlign = "center"; g.fillText(s.station, X(lx), Y(ly));
  }
  g.fillStyle = INK; g.beginPath(); g.arc(X(ox), Y(oy), 3, 0, 2 * Math.PI); g.fill();
  // Scale bar, bottom left.
  const bar = [0.1, 0.2, 0.5, 1, 2, 5].find(b => b / mpp >= 60) || 5;
  line([[cx - (w / 2 - 12) * mpp, cy - (h / 2 - 12) * mpp], [cx - (w / 2 - 12) * mpp + bar, cy - (h / 2 - 12) * mpp]], INK, 2);
  g.fillStyle = INK; g.textAlign = "left"; g.fillText(`${bar} m`, 12, h - 22);
}

function redraw() {
  if (!frame) return;
  ensureViews(frame.status.scanners.length);
  frame.status.scanners.forEach((sc, i) => {
    const scan = frame.scans[i];
    views[i].caption.textContent = scan
      ? `${sc.name}: scan ${scan.detect.scan_number}, ${scan.points.length / 4} points, age ${scan.age_ms} ms`
      : `${sc.name}: no scan yet (${sc.state})`;
    drawScan(views[i], scan);
  });
}

function cell(station, field, value, text) {
  return `<td class="v" data-station="${esc(station)}" data-field="${field}" data-value="${value}">${esc(text)}</td>`;
}

function showStations() {
  const scanNumber = {};
  frame.scans.forEach(s => { if (s) scanNumber[s.detect.scanner] = s.detect.scan_number; });
  let html = "<h2>Stations</h2>";
  if (!frame.stations.length) html += `<div class="bad">no station detected yet (configured: ${esc(frame.status.stations.join(", "))})</div>`;
  for (const s of frame.stations) {
    const c = s.correction, scan = scanNumber[s.scanners[0]];
    const stale = s.age_ms > 1000;
    html += `<h2>${esc(s.station)} <span class="${stale ? "bad" : "ok"}">${stale ? "stale" : "live"}</span></h2>
      <div class="corr" data-station="${esc(s.station)}" data-label="correction">Correction: still to move, in the docking pose's axes (0 = docked)</div>
      <table class="big"><tr><td>dx</td>${cell(s.station, "dx", c.dx, (c.dx * 1000).toFixed(1))}<td>mm</td><td class="dir">+ forward</td></tr>
      <tr><td>dy</td>${cell(s.station, "dy", c.dy, (c.dy * 1000).toFixed(1))}<td>mm</td><td class="dir">+ to the left</td></tr>
      <tr><td>dyaw</td>${cell(s.station, "dyaw", c.dyaw, (c.dyaw * 180 / Math.PI).toFixed(2))}<td>°</td><td class="dir">+ counter-clockwise</td></tr></table>
      <table><tr><td>rms</td>${cell(s.station, "rms", s.rms, (s.rms * 1000).toFixed(2))}<td>mm</td></tr>
      <tr><td>points</td>${cell(s.station, "points", s.points, s.points)}<td></td></tr>
      <tr><td>markers</td>${cell(s.station, "markers", s.markers.length, s.markers.join(", ") || "none")}<td></td></tr>
      <tr><td>age</td>${cell(s.station, "age", s.age_ms / 1000, s.age_ms)}<td>ms</td></tr>
      <tr><td>held</td>${cell(s.station, "held", s.held ? 1 : 0, s.held ? "yes (outlier?)" : "no")}<td></td></tr>
      <tr><td>scan</td>${cell(s.station, "scan", scan === undefined ? "" : scan, scan === undefined ? "–" : scan)}<td></td></tr></table>`;
  }
  document.getElementById("stations").innerHTML = html;
}

function showScanners() {
  let html = "<h2>Scanners</h2>";
  for (const s of frame.status.scanners) {
    const rows = [["state", s.state], ["rate", `${s.scan_rate_hz} Hz`], ["datagrams", s.datagrams], ["scans", s.scans],
      ["rejected source", s.rejected_source], ["malformed", s.malformed], ["rejected", s.rejected],
      ["incomplete", s.incomplete], ["dropped", s.dropped], ["pipeline errors", s.pipeline_errors],
      ["latency p99", s.latency_us ? `${s.latency_us.p99} µs` : "–"]];
    html += `<h2>${esc(s.name)} <span class="${s.state === "streaming" ? "ok" : "bad"}">${esc(s.state)}</span></h2><table>` +
      rows.map(([k, v]) => `<tr><td>${k}</td><td class="v" data-scanner="${esc(s.name)}" data-field="${k.replace(/ /g, "_")}">${esc(v)}</td></tr>`).join("") +
      "</table>";
    if (s.cola2) html += `<div>CoLa2: ${esc(s.cola2.state)}${s.cola2.last_error ? ` — <span class="bad">${esc(s.cola2.last_error)}</span>` : ""}</div>`;
  }
  document.getElementById("scanners").innerHTML = html;
}

function connect() {
  const es = new EventSource("events");
  const conn = document.getElementById("conn");
  // The state line from the first frame on: "live" as soon as something is drawn, the frame
  // rate once 2 s of frames have been counted.
  let frames = 0, since = performance.now(), rate = null;
  es.onmessage = ev => {
    frame = JSON.parse(ev.data);
    frames++;
    const dt = (performance.now() - since) / 1000;
    if (dt >= 2) { rate = frames / dt; frames = 0; since = performance.now(); }
    conn.textContent = `live: ${rate === null ? "" : `${rate.toFixed(1)} frames/s, `}frame ${frame.frame}, dockd ${frame.status.version}`;
    showStations(); showScanners(); redraw();
  };
  // EventSource reconnects by itself; say so while it does.
  es.onerror = () => { conn.innerHTML = '<span class="bad">disconnected, retrying…</span>'; };
}

window.addEventListener("resize", redraw);
connect();
