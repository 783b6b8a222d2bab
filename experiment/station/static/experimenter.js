// The experimenter's page: the real and the estimated robot and their traces, the live λ_min(P⁻¹) curve,
// the condition, the plan position, the time; start / pause / resume / abort; the device's and the
// participant page's state.
import { SceneView, clock, BLUE, ORANGE } from "./scene.js";
import { connect } from "./socket.js";

const $ = (id) => document.getElementById(id);
const view = new SceneView($("scene"));
const plot = $("plot"), pg = plot.getContext("2d");
let msg = null, up = false, seq = 0;
let trial = -1, rows = [], columns = [];

const sock = connect("/ws/experimenter", (m) => {
  msg = m;
  const h = m.history;
  if (h) {
    if (h.trial !== trial || h.from === 0) { trial = h.trial; rows = []; }
    columns = h.columns;
    if (h.from === rows.length) rows.push(...h.rows);
  }
}, (v) => { up = v; });

for (const name of ["start", "pause", "resume", "abort"]) {
  $(name).addEventListener("click", () => {
    if (name === "abort" && !confirm("Abort the running trial? It is recorded as aborted.")) return;
    sock.send({ type: "command", name, seq: ++seq });
  });
}

function col(name) { return columns.indexOf(name); }

function drawPlot(limit) {
  const dpr = window.devicePixelRatio || 1, r = plot.getBoundingClientRect();
  const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
  if (plot.width !== w || plot.height !== h) { plot.width = w; plot.height = h; }
  const g = pg, L = 44 * dpr, B = 20 * dpr, T = 8 * dpr, R = 22 * dpr;
  g.fillStyle = "#fff"; g.fillRect(0, 0, w, h);
  const it = col("t"), il = col("lambda_min");
  const pts = rows.filter((row) => row[il] !== null);
  plot.dataset.points = String(pts.length);
  if (!pts.length) {
    g.fillStyle = "#888"; g.font = (12 * dpr) + "px sans-serif"; g.textAlign = "center"; g.textBaseline = "middle";
    g.fillText("no trial data yet", w / 2, h / 2);
    return;
  }
  const ymax = Math.max(1e-6, ...pts.map((row) => row[il])) * 1.1, tmax = Math.max(limit || 1, 1);
  const X = (t) => L + (w - L - R) * t / tmax, Y = (v) => h - B - (h - B - T) * v / ymax;
  g.strokeStyle = "#ccc"; g.lineWidth = 1; g.strokeRect(L, T, w - L - R, h - B - T);
  g.fillStyle = "#444"; g.font = (11 * dpr) + "px sans-serif"; g.textAlign = "right"; g.textBaseline = "middle";
  for (const f of [0, 0.5, 1]) g.fillText((ymax * f / 1.1).toPrecision(3), L - 4 * dpr, Y(ymax * f / 1.1));
  g.textAlign = "center"; g.textBaseline = "top";
  for (const f of [0, 0.25, 0.5, 0.75, 1]) g.fillText(Math.round(tmax * f) + " s", X(tmax * f), h - B + 3 * dpr);
  g.strokeStyle = BLUE; g.lineWidth = 1.5 * dpr; g.beginPath();
  pts.forEach((row, i) => (i ? g.lineTo(X(row[it]), Y(row[il])) : g.moveTo(X(row[it]), Y(row[il]))));
  g.stroke();
}

function seen(flow) {  // what the participant's page shows now
  const s = flow.screen || {};
  if (flow.phase === "trial") return flow.paused ? "the trial, paused" : "the trial";
  if (flow.phase === "instructions") return "instructions: " + s.pages.map((p) => p.title).join(" / ");
  if (flow.phase === "break") return "a break, " + clock(s.seconds_left || 0) + " left";
  if (flow.phase === "questionnaire") return "the questionnaire";
  return s.title || "";
}

function text(id, v) { const e = $(id); if (e.textContent !== v) e.textContent = v; }

function frame() {
  requestAnimationFrame(frame);
  text("conn", up ? "connected" : "connection to the station lost: reconnecting…");
  $("conn").className = up ? "ok" : "bad";
  if (!msg) return;
  const flow = msg.state.flow, live = msg.state.live, you = msg.you || {};
  const running = flow.phase === "trial";
  text("phase", flow.phase + (flow.paused ? " (paused)" : ""));
  text("screen", seen(flow));
  text("waiting", flow.waiting || "");
  $("start").disabled = !flow.waiting;
  $("pause").disabled = !running || flow.paused;
  $("resume").disabled = !running || !flow.paused;
  $("abort").disabled = !running;
  $("paused").hidden = !(running && flow.paused);
  text("paused", flow.pause_text || "");
  text("reply", you.error ? you.command + ": " + you.error : "");
  const p = flow.participant;
  text("participant", p.connected ? "connected" + (p.connections > 1 ? ` (${p.connections} pages; the newest steers)` : "")
    + (p.ready ? ", has read the instructions" : "") : "NOT CONNECTED");
  $("participant").className = p.connected ? "ok" : "bad";
  text("device", flow.device.name ? flow.device.name + ": " + flow.device.state : "—");
  $("device").className = flow.device.ok ? "" : "bad";
  text("progress", flow.progress || "");
  const ul = $("notices"), notes = flow.notices.join("\n");
  if (ul.dataset.text !== notes) {
    ul.dataset.text = notes;
    ul.replaceChildren(...flow.notices.map((n) => { const li = document.createElement("li"); li.textContent = n; return li; }));
  }
  if (!live) {
    text("plan", ""); text("condition", ""); text("time", ""); text("lambda", ""); text("error", "");
    view.begin(null); view.finish(); drawPlot(1);
    return;
  }
  text("plan", live.plan);
  text("condition", live.condition);
  text("time", live.t.toFixed(1) + " s of " + live.time_limit + " s " +
    (running ? "(" + clock(live.time_left) + " left)" : "(the last trial, over)"));
  text("lambda", live.lambda_min === null ? "—" : live.lambda_min.toPrecision(4));
  const e = Math.hypot(live.true_robot[0] - live.robot[0], live.true_robot[1] - live.robot[1]);
  text("error", e.toFixed(3) + " m");
  view.begin(live.bounds);
  view.common(live, live.real_tiles || null);
  const ix = col("x"), iy = col("y"), jx = col("x_est"), jy = col("y_est");
  view.polyline(rows.map((r) => [r[jx], r[jy]]), "rgba(26,77,230,0.45)", 1.5, false, [4, 3]);
  view.polyline(rows.map((r) => [r[ix], r[iy]]), "rgba(230,128,0,0.6)", 1.5, false);
  if (rows.length) view.mark("traces");
  view.robot(live.true_robot, ORANGE, "real_robot", true);
  if (live.force) view.arrow(live.point, [live.force[0] * 0.3, live.force[1] * 0.3], "rgb(140,60,200)", "force");
  view.finish();
  drawPlot(live.time_limit);
}
requestAnimationFrame(frame);
