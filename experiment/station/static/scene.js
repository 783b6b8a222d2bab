// Drawing the scene on a canvas, shared by both pages. World metres, y up; the view fits the trial's
// bounds. Colours as in the paper's Figs. 3-4 (and the replay player): the estimated robot and its path
// blue, the controlled point and the arrow green, markers black, switches grey / red (next) / green
// (activated), tiles light grey / red (shown visited); the real robot (experimenter only) orange.
export const BLUE = "rgb(26,77,230)", ORANGE = "rgb(230,128,0)", GREEN = "rgb(26,179,51)";
export const RED = "rgb(217,26,26)", GREY = "rgb(110,110,110)", DARKGREEN = "rgb(0,120,30)";

export class SceneView {
  constructor(canvas) {
    this.cv = canvas;
    this.g = canvas.getContext("2d");
    this.S = 1; this.ox = 0; this.oy = 0; this.px = 1; this.b = [-3, -3, 3, 3];
  }
  // size the canvas to its box and fit the bounds [x0, y0, x1, y1]
  begin(bounds) {
    const cv = this.cv, dpr = window.devicePixelRatio || 1, r = cv.getBoundingClientRect();
    const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
    if (cv.width !== w || cv.height !== h) { cv.width = w; cv.height = h; }
    this.px = dpr; this.b = bounds || this.b;
    const [x0, y0, x1, y1] = this.b;
    this.S = Math.min(w / (x1 - x0), h / (y1 - y0));
    this.ox = (w - this.S * (x1 - x0)) / 2; this.oy = (h - this.S * (y1 - y0)) / 2;
    this.g.setTransform(1, 0, 0, 1, 0, 0);
    this.g.fillStyle = "#fafafa"; this.g.fillRect(0, 0, w, h);
    this.drawn = [];
    return this;
  }
  X(x) { return this.ox + (x - this.b[0]) * this.S; }
  Y(y) { return this.cv.height - this.oy - (y - this.b[1]) * this.S; }
  // canvas pixels (CSS px from the element's corner) -> world metres
  toWorld(cssX, cssY) {
    const p = this.px;
    return [(cssX * p - this.ox) / this.S + this.b[0], (this.cv.height - cssY * p - this.oy) / this.S + this.b[1]];
  }
  mark(name) { if (!this.drawn.includes(name)) this.drawn.push(name); }
  finish() { this.cv.dataset.drawn = this.drawn.join(" "); }

  grid() {
    const g = this.g, [x0, y0, x1, y1] = this.b;
    g.strokeStyle = "#e6e6e6"; g.lineWidth = 1;
    for (let x = Math.ceil(x0); x <= x1; x++) this.seg(this.X(x), this.Y(y0), this.X(x), this.Y(y1));
    for (let y = Math.ceil(y0); y <= y1; y++) this.seg(this.X(x0), this.Y(y), this.X(x1), this.Y(y));
  }
  seg(ax, ay, bx, by) { const g = this.g; g.beginPath(); g.moveTo(ax, ay); g.lineTo(bx, by); g.stroke(); }

  tiles(tiles, real) {  // tiles: [[x, y, shownVisited]], real: [0/1] (experimenter)
    const g = this.g, h = 0.45 * this.S / 2;
    tiles.forEach(([x, y, v], i) => {
      g.fillStyle = v ? "rgba(217,26,26,0.85)" : "rgba(200,200,200,0.7)";
      g.fillRect(this.X(x) - h, this.Y(y) - h, 2 * h, 2 * h);
      if (real && real[i]) {
        g.strokeStyle = ORANGE; g.lineWidth = 2.5 * this.px;
        g.strokeRect(this.X(x) - h + 2 * this.px, this.Y(y) - h + 2 * this.px, 2 * h - 4 * this.px, 2 * h - 4 * this.px);
      }
    });
    this.mark("tiles");
    if (real) this.mark("real_tiles");
  }
  switches(sw) {  // [[x, y, "off" | "next" | "done"]]
    const g = this.g, h = 0.3 * this.S / 2;
    for (const [x, y, s] of sw) {
      g.fillStyle = s === "done" ? GREEN : (s === "next" ? RED : GREY);
      g.fillRect(this.X(x) - h, this.Y(y) - h, 2 * h, 2 * h);
    }
    this.mark("switches");
  }
  markers(ms) {
    const g = this.g;
    g.fillStyle = "#000";
    for (const [x, y] of ms) { g.beginPath(); g.arc(this.X(x), this.Y(y), 0.07 * this.S, 0, 2 * Math.PI); g.fill(); }
    this.mark("markers");
  }
  polyline(pts, col, width, closed, dash) {
    if (!pts || pts.length < 2) return;
    const g = this.g;
    g.strokeStyle = col; g.lineWidth = width * this.px; g.setLineDash(dash ? dash.map((d) => d * this.px) : []);
    g.beginPath();
    pts.forEach(([x, y], i) => (i ? g.lineTo(this.X(x), this.Y(y)) : g.moveTo(this.X(x), this.Y(y))));
    if (closed) g.closePath();
    g.stroke(); g.setLineDash([]);
  }
  path(pts) { this.polyline(pts, BLUE, 2.5, true); this.mark("path"); }
  robot([x, y, th], col, name, hollow) {  // a unicycle: a disc with its heading
    const g = this.g, r = 0.16 * this.S, cx = this.X(x), cy = this.Y(y);
    g.lineWidth = 2.5 * this.px; g.strokeStyle = col; g.fillStyle = col;
    g.beginPath(); g.arc(cx, cy, r, 0, 2 * Math.PI);
    if (hollow) g.stroke(); else { g.globalAlpha = 0.85; g.fill(); g.globalAlpha = 1; }
    g.strokeStyle = hollow ? col : "#fff";
    this.seg(cx, cy, cx + 1.6 * r * Math.cos(th), cy - 1.6 * r * Math.sin(th));
    this.mark(name);
  }
  point([x, y]) {
    const g = this.g;
    g.fillStyle = GREEN; g.strokeStyle = "#fff"; g.lineWidth = 2 * this.px;
    g.beginPath(); g.arc(this.X(x), this.Y(y), 0.09 * this.S, 0, 2 * Math.PI); g.fill(); g.stroke();
    this.mark("controlled_point");
  }
  arrow([x, y], [dx, dy], col, name) {  // from (x, y) by (dx, dy) metres
    const len = Math.hypot(dx, dy);
    if (!(len > 1e-4)) { this.mark(name); return; }
    const g = this.g, ax = this.X(x), ay = this.Y(y), bx = this.X(x + dx), by = this.Y(y + dy);
    const th = Math.atan2(by - ay, bx - ax), head = Math.min(0.15 * this.S, 0.5 * len * this.S);
    g.strokeStyle = col; g.fillStyle = col; g.lineWidth = 4 * this.px;
    this.seg(ax, ay, bx - 0.6 * head * Math.cos(th), by - 0.6 * head * Math.sin(th));
    g.beginPath(); g.moveTo(bx, by);
    g.lineTo(bx - head * Math.cos(th - 0.45), by - head * Math.sin(th - 0.45));
    g.lineTo(bx - head * Math.cos(th + 0.45), by - head * Math.sin(th + 0.45));
    g.closePath(); g.fill();
    this.mark(name);
  }
  // the part both pages draw: the layout, the estimated robot, its path, the point and (CG-V) the arrow
  common(v, real) {
    this.grid();
    if (v.tiles) this.tiles(v.tiles, real);
    if (v.switches) this.switches(v.switches);
    this.markers(v.markers);
    this.path(v.path);
    this.robot(v.robot, BLUE, "estimated_robot", false);
    this.point(v.point);
    if (v.arrow) this.arrow(v.point, v.arrow, DARKGREEN, "arrow");
  }
}

export function clock(seconds) {
  const s = Math.max(0, Math.ceil(seconds));
  return Math.floor(s / 60) + ":" + String(s % 60).padStart(2, "0");
}
