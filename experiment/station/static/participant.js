// The participant's page: what the paper's participants saw (Figs. 3-4) - the estimated robot, its path,
// the markers, the controlled point, the switches or tiles, the arrow of eq. (5) in CG-V, the time left -
// and the session's screens (instructions, breaks, the questionnaire). Sends the input at 60 Hz.
import { SceneView, clock } from "./scene.js";
import { Inputs, DRAG_PX } from "./input.js";
import { connect } from "./socket.js";

const $ = (id) => document.getElementById(id);
const view = new SceneView($("scene"));
const inputs = new Inputs($("scene"));
let msg = null, shownScreen = "", up = false;

const sock = connect("/ws/participant", (m) => { msg = m; }, (v) => { up = v; });
setInterval(() => {
  const d = inputs.read();
  sock.send({ type: "input", x: d.x, y: d.y, source: d.source });
}, 1000 / 60);
$("finish").addEventListener("click", () => {
  if (confirm("End the trial now?")) sock.send({ type: "finish" });
});

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v; else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}
function paragraphs(text) { return String(text).split(/\n\s*\n/).map((p) => el("p", {}, p.replace(/\n/g, " "))); }

function questionnaireCard(f, card) {
  const form = el("form", { id: "questionnaire" });
  form.append(el("h1", {}, "Questionnaire"), el("p", { class: "question" }, f.question));
  const scale = [];
  for (let v = f.scale_min; v <= f.scale_max; v++) scale.push(v);
  for (const sc of f.scenarios) {
    const box = el("fieldset", {}, el("legend", {}, sc.title));
    for (const it of sc.items) {
      const row = el("div", { class: "rating" }, el("span", { class: "label" }, it.label),
        el("span", { class: "anchor" }, f.scale_min + " = " + f.low_anchor));
      for (const v of scale) {
        row.append(el("label", {}, el("input", { type: "radio", name: "r_" + it.id, value: String(v) }), String(v)));
      }
      row.append(el("span", { class: "anchor" }, f.scale_max + " = " + f.high_anchor));
      box.append(row);
    }
    const pref = el("div", { class: "preferred" }, el("span", { class: "label" }, f.preference_question));
    for (const it of sc.items) {
      pref.append(el("label", {}, el("input", { type: "radio", name: "p_" + sc.id, value: it.id }), it.label));
    }
    box.append(pref);
    form.append(box);
  }
  form.append(el("p", { id: "formerror", class: "error" }), el("button", { type: "submit", id: "submit" }, "Submit"));
  form.addEventListener("submit", (e) => {
    e.preventDefault();
    const ratings = {}, preferred = {};
    for (const sc of f.scenarios) {
      for (const it of sc.items) {
        const c = form.querySelector(`input[name="r_${it.id}"]:checked`);
        if (c) ratings[it.id] = Number(c.value);
      }
      const p = form.querySelector(`input[name="p_${sc.id}"]:checked`);
      if (p) preferred[sc.id] = p.value;
    }
    sock.send({ type: "answers", answers: { ratings, preferred } });
  });
  card.append(form);
}

function renderScreen(flow) {
  const key = flow.phase + JSON.stringify(flow.screen);
  const overlay = $("overlay"), card = $("card");
  if (flow.phase === "trial") { overlay.hidden = true; shownScreen = key; return; }
  overlay.hidden = false;
  if (key === shownScreen) return;  // rebuilt only when it changes (a form keeps what was ticked)
  shownScreen = key;
  card.replaceChildren();
  card.dataset.phase = flow.phase;
  const s = flow.screen || {};
  if (flow.phase === "instructions") {
    for (const p of s.pages) card.append(el("h1", {}, p.title), ...paragraphs(p.text));
    const ready = el("button", { type: "button", id: "ready" }, "I have read this");
    ready.addEventListener("click", () => { sock.send({ type: "ready" }); ready.disabled = true;
      ready.textContent = "Thank you: the experimenter will start the trial"; });
    card.append(ready);
  } else if (flow.phase === "questionnaire") {
    questionnaireCard(s, card);
  } else {
    card.append(el("h1", {}, s.title || ""), ...paragraphs(s.text || ""));
    if (s.seconds_left !== undefined) card.append(el("p", { class: "countdown", id: "countdown" }, clock(s.seconds_left)));
  }
}

function frame() {
  requestAnimationFrame(frame);
  const conn = $("conn");
  conn.textContent = up ? "" : "connection lost: reconnecting…";
  conn.className = up ? "" : "bad";
  if (!msg) return;
  const flow = msg.state.flow, live = msg.state.live;
  renderScreen(flow);
  const err = $("formerror");
  if (err) err.textContent = flow.form_error || "";
  const standby = msg.you && msg.you.active === false;
  const pause = $("pause");
  const pausedText = !up ? "The connection to the station was lost; the trial is paused until it is back."
    : (standby ? "Another participant screen has taken over." : (flow.paused ? flow.pause_text : ""));
  pause.hidden = !(flow.phase === "trial" && pausedText);
  pause.textContent = "Paused. " + pausedText;
  $("finish").hidden = !(flow.phase === "trial" && live && live.can_finish);
  if (flow.phase !== "trial" || !live) {
    $("timeleft").textContent = ""; $("task").textContent = "";
    view.begin(null); view.finish();
    return;
  }
  $("timeleft").textContent = "time left " + clock(live.time_left);
  $("task").textContent = live.task === "switches" ? "Activate the switches in order: the next one is red"
    : "Visit every tile: red tiles are visited";
  view.begin(live.bounds);
  view.common(live, null);
  const d = inputs.read().drag;
  if (d) {  // the virtual handle of a mouse drag: its centre, its reach (full rate) and where it is
    const r = view.cv.getBoundingClientRect(), p = view.px, g = view.g;
    const cx = (d.x0 - r.left) * p, cy = (d.y0 - r.top) * p;
    g.strokeStyle = "rgba(0,0,0,0.3)"; g.lineWidth = 1.5 * p;
    g.beginPath(); g.arc(cx, cy, DRAG_PX * p, 0, 2 * Math.PI); g.stroke();
    view.seg(cx, cy, (d.x - r.left) * p, (d.y - r.top) * p);
  }
  view.finish();
}
requestAnimationFrame(frame);
