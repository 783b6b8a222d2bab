// The replay player (see experiment/replay/player.py): reads the JSON in #trial-data, draws the scene and
// the λ_min(P⁻¹) plot on canvases. Inlined into one self-contained HTML file; loads nothing.
"use strict";
(function () {
const errBox = document.getElementById("errors");
window.addEventListener("error", function (e) { errBox.textContent += "error: " + e.message + "\n"; });
const D = JSON.parse(document.getElementById("trial-data").textContent);
const M = D.meta, F = D.frames, T = F.t, N = T.length;
const BLUE = "rgb(26,77,230)", ORANGE = "rgb(230,128,0)", GREEN = "rgb(26,179,51)", RED = "rgb(217,26,26)";
const GREY = "rgb(128,128,128)";
const $ = (id) => document.getElementById(id);
const scene = $("scene"), plot = $("plot"), scrub = $("scrub"), playBtn = $("play");
const speedSel = $("speed"), realBox = $("real"), clock = $("clock");
const tEnd = N ? T[N - 1] : 0, TRAIL = M.trail_s, FORCE_M_PER_N = 2;
let cur = N ? T[0] : 0, playing = false, lastWall = null;

$("sub").textContent = "file " + M.file + " · operator " + M.operator + " · attempt " + M.attempt +
  " · navstudy " + M.software_version + " · " + M.status + " · " + M.steps + " steps" +
  (M.stride > 1 ? " (shown every " + M.stride + " steps)" : "") +
  (M.counterfactual_of ? " · COUNTERFACTUAL (open-loop re-use of another trial's input)" : "");
if (M.notice) { const n = $("notice"); n.textContent = M.notice; n.style.display = "block"; }
scrub.min = N ? T[0] : 0; scrub.max = tEnd; scrub.step = M.frame_dt || 0.05; scrub.value = cur;

// metrics table and legend
const mt = $("metrics");
for (const [k, v] of D.metrics) {
  const tr = document.createElement("tr");
  const a = document.createElement("td"); a.textContent = k;
  const b = document.createElement("td"); b.className = "v"; b.textContent = v;
  tr.appendChild(a); tr.appendChild(b); mt.appendChild(tr);
}
$("metricsfrom").textContent = (M.notice ? "as far as the log goes, " : "whole trial, ") + D.metrics_from;
function key(col, text, border) {
  const d = document.createElement("div");
  const s = document.createElement("span"); s.className = "key";
  if (border) { s.style.border = "2px solid " + col; } else { s.style.background = col; }
  d.appendChild(s); d.appendChild(document.createTextNode(text)); $("legend").appendChild(d);
}
key(BLUE, "estimated robot and path (what the participant saw)");
key(GREEN, "controlled point");
if (F.arrow) key("rgb(0,120,30)", "feedback arrow on the screen (CG-V)");
if (F.force) key("rgb(140,60,200)", "force on the hand (CG-H), " + FORCE_M_PER_N + " m per N: felt, not seen (dashed)");
if (D.switches) { key(RED, "next switch"); key(GREEN, "activated switch"); key(GREY, "switch"); }
if (D.tiles) { key(RED, "tile shown visited (by the estimated robot)"); key(ORANGE, "tile really visited", true); }
key(ORANGE, "true robot and its trail, the last " + TRAIL + " s strong (toggle: show what really happened)");

// lookups
function floorIndex(arr, t) {  // largest i with arr[i] <= t, or -1
  let lo = 0, hi = arr.length - 1, ans = -1;
  while (lo <= hi) { const mid = (lo + hi) >> 1; if (arr[mid] <= t) { ans = mid; lo = mid + 1; } else hi = mid - 1; }
  return ans;
}
const tileEst = D.tiles ? new Array(D.tiles.pos.length).fill(Infinity) : null;
const tileReal = D.tiles ? new Array(D.tiles.pos.length).fill(Infinity) : null;
if (D.tiles) { for (const [i, t] of D.tiles.est) tileEst[i] = t; for (const [i, t] of D.tiles.real) tileReal[i] = t; }

// world -> canvas
function fit(cv) {
  const dpr = window.devicePixelRatio || 1, r = cv.getBoundingClientRect();
  const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
  if (cv.width !== w || cv.height !== h) { cv.width = w; cv.height = h; }
  return dpr;
}
const [bx0, bx1, by0, by1] = D.bounds;
let S = 1, ox = 0, oy = 0, px = 1;
function setView() {
  px = fit(scene);
  S = Math.min(scene.width / (bx1 - bx0), scene.height / (by1 - by0));
  ox = (scene.width - S * (bx1 - bx0)) / 2; oy = (scene.height - S * (by1 - by0)) / 2;
}
const X = (x) => ox + (x - bx0) * S, Y = (y) => scene.height - oy - (y - by0) * S;

function seg(g, x0, y0, x1, y1) { g.beginPath(); g.moveTo(x0, y0); g.lineTo(x1, y1); g.stroke(); }
function poly(g, n, xy, closed) {  // xy(i) -> [x, y] in canvas pixels
  g.beginPath();
  for (let i = 0; i < n; i++) { const [x, y] = xy(i); if (i) g.lineTo(x, y); else g.moveTo(x, y); }
  if (closed) g.closePath();
  g.stroke();
}
function robot(g, x, y, th, col, alpha) {
  const L = 0.22;
  const c = Math.cos(th), s = Math.sin(th);
  g.globalAlpha = alpha; g.fillStyle = col; g.beginPath();
  g.moveTo(X(x + L * c), Y(y + L * s));
  g.lineTo(X(x - 0.6 * L * c - 0.5 * L * s), Y(y - 0.6 * L * s + 0.5 * L * c));
  g.lineTo(X(x - 0.6 * L * c + 0.5 * L * s), Y(y - 0.6 * L * s - 0.5 * L * c));
  g.closePath(); g.fill(); g.globalAlpha = 1;
}
function arrowTo(g, x, y, dx, dy, col, dashed) {
  const len = Math.hypot(dx, dy); if (len < 1e-6) return;
  const ux = dx / len, uy = dy / len, hl = Math.min(0.3 * len, 0.1), hw = 0.04;
  g.strokeStyle = col; g.fillStyle = col; g.lineWidth = 2.5 * px;
  if (dashed) g.setLineDash([5 * px, 4 * px]);
  g.beginPath(); g.moveTo(X(x), Y(y)); g.lineTo(X(x + dx - hl * ux), Y(y + dy - hl * uy)); g.stroke();
  g.setLineDash([]);
  g.beginPath(); g.moveTo(X(x + dx), Y(y + dy));
  g.lineTo(X(x + dx - hl * ux - hw * uy), Y(y + dy - hl * uy + hw * ux));
  g.lineTo(X(x + dx - hl * ux + hw * uy), Y(y + dy - hl * uy - hw * ux)); g.closePath(); g.fill();
}

function drawScene(t) {
  setView();
  const g = scene.getContext("2d"), real = realBox.checked;
  g.clearRect(0, 0, scene.width, scene.height);
  // grid every 0.5 m
  g.strokeStyle = "#eee"; g.lineWidth = 1;
  for (let x = Math.ceil(bx0 * 2) / 2; x <= bx1; x += 0.5) seg(g, X(x), Y(by0), X(x), Y(by1));
  for (let y = Math.ceil(by0 * 2) / 2; y <= by1; y += 0.5) seg(g, X(bx0), Y(y), X(bx1), Y(y));
  g.strokeStyle = "#ccc"; g.beginPath(); g.moveTo(X(0), Y(by0)); g.lineTo(X(0), Y(by1));
  g.moveTo(X(bx0), Y(0)); g.lineTo(X(bx1), Y(0)); g.stroke();
  const k = Math.max(0, floorIndex(T, t));
  // tiles
  if (D.tiles) {
    const h = D.tiles.size / 2;
    D.tiles.pos.forEach(([x, y], i) => {
      g.fillStyle = tileEst[i] <= t ? "rgba(217,26,26,0.85)" : "rgba(204,204,204,0.6)";
      g.fillRect(X(x - h), Y(y + h), 2 * h * S, 2 * h * S);
      if (real && tileReal[i] <= t) {
        g.strokeStyle = ORANGE; g.lineWidth = 2.5 * px;
        g.strokeRect(X(x - 0.7 * h), Y(y + 0.7 * h), 1.4 * h * S, 1.4 * h * S);
      }
    });
  }
  // markers
  g.fillStyle = "#000";
  for (const [x, y] of D.markers) { g.beginPath(); g.arc(X(x), Y(y), 0.06 * S, 0, 2 * Math.PI); g.fill(); }
  // switches as displayed
  if (D.switches) {
    const j = floorIndex(D.switches.t, t), st = j >= 0 ? D.switches.state[j] : D.switches.state[0];
    D.switches.pos.forEach(([x, y], i) => {
      g.fillStyle = st[i] === "2" ? GREEN : (st[i] === "1" ? RED : GREY);
      g.fillRect(X(x - 0.15), Y(y + 0.15), 0.3 * S, 0.3 * S);
      g.fillStyle = "#fff"; g.font = (11 * px) + "px sans-serif"; g.textAlign = "center"; g.textBaseline = "middle";
      g.fillText(String(i), X(x), Y(y));  // the index the events name (0-based)
    });
  }
  // path (interpolated between keyframes of the same size)
  const P = D.path;
  if (P.t.length) {
    let j = floorIndex(P.t, t); if (j < 0) j = 0;
    let pts = P.pts[j];
    if (j + 1 < P.t.length && P.pts[j + 1].length === pts.length && P.t[j + 1] > P.t[j]) {
      const a = Math.min(1, Math.max(0, (t - P.t[j]) / (P.t[j + 1] - P.t[j]))), q = P.pts[j + 1];
      pts = pts.map((v, i) => v + a * (q[i] - v));
    }
    g.strokeStyle = BLUE; g.lineWidth = 2 * px;
    poly(g, pts.length / 2, (i) => [X(pts[2 * i]), Y(pts[2 * i + 1])], true);
  }
  if (!N) return;
  // what really happened
  if (real) {
    const k0 = Math.max(0, floorIndex(T, t - TRAIL));
    g.strokeStyle = "rgba(230,128,0,0.18)"; g.lineWidth = 1 * px;
    poly(g, k0 + 1, (i) => [X(F.tru[3 * i]), Y(F.tru[3 * i + 1])], false);
    g.strokeStyle = "rgba(230,128,0,0.7)"; g.lineWidth = 1.5 * px;
    poly(g, k - k0 + 1, (i) => [X(F.tru[3 * (k0 + i)]), Y(F.tru[3 * (k0 + i) + 1])], false);
    robot(g, F.tru[3 * k], F.tru[3 * k + 1], F.tru[3 * k + 2], ORANGE, 0.85);
  }
  robot(g, F.est[3 * k], F.est[3 * k + 1], F.est[3 * k + 2], BLUE, 1);
  const ux = F.usr[2 * k], uy = F.usr[2 * k + 1];
  g.fillStyle = GREEN; g.beginPath(); g.arc(X(ux), Y(uy), 0.05 * S, 0, 2 * Math.PI); g.fill();
  if (F.arrow) arrowTo(g, ux, uy, F.arrow[2 * k], F.arrow[2 * k + 1], "rgb(0,120,30)", false);
  if (F.force) arrowTo(g, ux, uy, FORCE_M_PER_N * F.force[2 * k], FORCE_M_PER_N * F.force[2 * k + 1],
                       "rgb(140,60,200)", true);
  // heads-up text
  g.fillStyle = "#222"; g.font = (13 * px) + "px sans-serif"; g.textAlign = "left"; g.textBaseline = "top";
  const lines = ["t = " + t.toFixed(2) + " s / " + M.time_limit + " s   (" + M.condition + ")"];
  if (D.tiles) {
    const shown = tileEst.filter((v) => v <= t).length, really = tileReal.filter((v) => v <= t).length;
    lines.push("tiles shown visited: " + shown + (real ? "   really visited: " + really : ""));
  }
  if (D.switches) {
    const j = floorIndex(D.switches.t, t), st = j >= 0 ? D.switches.state[j] : D.switches.state[0];
    lines.push("switches activated: " + st.split("").filter((c) => c === "2").length + " / " + st.length);
  }
  if (real) {
    const e = Math.hypot(F.tru[3 * k] - F.est[3 * k], F.tru[3 * k + 1] - F.est[3 * k + 1]);
    lines.push("estimation error: " + e.toFixed(3) + " m");
  }
  lines.forEach((s, i) => g.fillText(s, 8 * px, (6 + 17 * i) * px));
}

// λ plot and time line
const lamMax = N ? Math.max.apply(null, F.lam) * 1.08 || 1 : 1;
const tMax = Math.max(M.time_limit || 0, tEnd) || 1;
const PL = 58, PR = 12, PT = 8, PB = 22;
const fmtTick = (v) => (v >= 1000 ? (v / 1000).toFixed(2) + "k" : (v >= 10 ? v.toFixed(0) : v.toPrecision(2)));
function drawPlot(t) {
  const dpr = fit(plot), g = plot.getContext("2d"), W = plot.width, H = plot.height, real = realBox.checked;
  const l = PL * dpr, r = W - PR * dpr, top = PT * dpr, bot = H - PB * dpr;
  const TX = (s) => l + (s / tMax) * (r - l), LY = (v) => bot - (v / lamMax) * (bot - top);
  g.clearRect(0, 0, W, H);
  g.font = (11 * dpr) + "px sans-serif"; g.fillStyle = "#444"; g.strokeStyle = "#ddd"; g.lineWidth = 1;
  const stepT = tMax > 200 ? 50 : (tMax > 60 ? 10 : (tMax > 20 ? 5 : 1));
  g.textAlign = "center"; g.textBaseline = "top";
  for (let s = 0; s <= tMax + 1e-9; s += stepT) {
    seg(g, TX(s), top, TX(s), bot); g.fillText(s + " s", TX(s), bot + 4 * dpr);
  }
  g.textAlign = "right"; g.textBaseline = "middle";
  for (let i = 0; i <= 4; i++) {
    const v = lamMax * i / 4;
    seg(g, l, LY(v), r, LY(v)); g.fillText(fmtTick(v), l - 4 * dpr, LY(v));
  }
  g.save(); g.translate(12 * dpr, (top + bot) / 2); g.rotate(-Math.PI / 2); g.textAlign = "center";
  g.fillText("λmin(P⁻¹)", 0, 0); g.restore();
  // events
  for (const [s, kind, , by] of D.events) {
    const x = TX(s);
    if (kind === "switch_activated") { g.strokeStyle = GREEN; g.lineWidth = 2 * dpr; seg(g, x, top, x, bot); }
    else if (kind === "tile_visited") {
      g.lineWidth = 1;
      if (by === "estimated") { g.strokeStyle = RED; seg(g, x, top, x, top + 10 * dpr); }
      else if (real) { g.strokeStyle = ORANGE; seg(g, x, bot - 10 * dpr, x, bot); }
    } else { g.strokeStyle = "#000"; g.lineWidth = 2 * dpr; seg(g, x, top, x, bot); }
  }
  // λ
  g.strokeStyle = BLUE; g.lineWidth = 1.3 * dpr;
  poly(g, N, (i) => [TX(T[i]), LY(F.lam[i])], false);
  // cursor
  g.strokeStyle = RED; g.lineWidth = 1.5 * dpr; g.beginPath(); g.moveTo(TX(t), top); g.lineTo(TX(t), bot); g.stroke();
  const k = Math.max(0, floorIndex(T, t));
  if (N) {
    g.fillStyle = RED; g.textAlign = "left"; g.textBaseline = "top";
    g.fillText("λ = " + F.lam[k].toPrecision(4), Math.min(TX(t) + 4 * dpr, r - 80 * dpr), top + 13 * dpr);
  }
}

const logBox = $("loglines");
let logShown = -2;
const logT = D.log.map((x) => x[0]);
let logReal = null;
function drawLog(t) {
  const j = floorIndex(logT, t), real = realBox.checked;
  if (j === logShown && real === logReal) return;
  logShown = j; logReal = real; logBox.textContent = "";
  for (let i = j; i >= 0; i--) {
    if (D.log[i][3] && !real) continue;  // not shown to the participant
    const d = document.createElement("div");
    d.textContent = D.log[i][0].toFixed(2) + " s  " + D.log[i][2];
    if (i === j) d.style.fontWeight = "bold";
    logBox.appendChild(d);
  }
}

function render() {
  clock.textContent = cur.toFixed(2) + " / " + tEnd.toFixed(2) + " s";
  scrub.value = cur;
  drawScene(cur); drawPlot(cur); drawLog(cur);
}
function seek(t) { cur = Math.min(tEnd, Math.max(N ? T[0] : 0, t)); render(); }
function setPlaying(p) {
  playing = p && N > 0; lastWall = null;
  playBtn.innerHTML = playing ? "&#10074;&#10074; Pause" : "&#9654; Play";
  if (playing) { if (cur >= tEnd) cur = T[0]; requestAnimationFrame(tick); }
}
function tick(now) {
  if (!playing) return;
  if (lastWall !== null) { cur += (now - lastWall) / 1000 * parseFloat(speedSel.value); }
  lastWall = now;
  if (cur >= tEnd) { cur = tEnd; render(); setPlaying(false); return; }
  render(); requestAnimationFrame(tick);
}
playBtn.addEventListener("click", () => setPlaying(!playing));
scrub.addEventListener("input", () => seek(parseFloat(scrub.value)));
realBox.addEventListener("change", render);
window.addEventListener("resize", render);
let dragging = false;
function plotSeek(e) {
  const rc = plot.getBoundingClientRect(), x = e.clientX - rc.left;
  seek((x - PL) / (rc.width - PL - PR) * tMax);
}
plot.addEventListener("mousedown", (e) => { dragging = true; plotSeek(e); });
window.addEventListener("mousemove", (e) => { if (dragging) plotSeek(e); });
window.addEventListener("mouseup", () => { dragging = false; });
window.addEventListener("keydown", (e) => {
  if (e.target && e.target.tagName === "SELECT") return;
  if (e.code === "Space") { e.preventDefault(); setPlaying(!playing); }
  else if (e.code === "ArrowRight") seek(cur + (M.frame_dt || 0.05) * (e.shiftKey ? 20 : 1));
  else if (e.code === "ArrowLeft") seek(cur - (M.frame_dt || 0.05) * (e.shiftKey ? 20 : 1));
});
// #t=SECONDS&real=1
const h = new URLSearchParams(location.hash.replace(/^#/, ""));
if (h.has("t")) cur = Math.min(tEnd, Math.max(0, parseFloat(h.get("t")) || 0));
if (h.get("real") === "1") realBox.checked = true;
render();
document.body.dataset.ready = "1";
document.body.dataset.frames = String(N);
})();
