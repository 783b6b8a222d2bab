// The participant's input: keyboard (arrows / WASD), mouse drag on the scene, gamepad (Gamepad API).
// Each gives a deflection d in the unit disc, screen up = +y; the server maps it to the rate u_h with the
// haptic device's mapping (experiment/station/mapping.py, which documents these rules):
//   keyboard: the unit vector of the keys held; mouse: drag vector / DRAG_PX; gamepad: left stick with a
//   radial dead zone DEAD rescaled to [0, 1], the d-pad as arrow keys. Several at once add up, clipped.
export const DRAG_PX = 120, DEAD = 0.15;
const KEYS = {
  ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, 1], ArrowDown: [0, -1],
  KeyA: [-1, 0], KeyD: [1, 0], KeyW: [0, 1], KeyS: [0, -1],
};

function clip(x, y) { const m = Math.hypot(x, y); return m > 1 ? [x / m, y / m] : [x, y]; }
function unit(x, y) { const m = Math.hypot(x, y); return m > 0 ? [x / m, y / m] : [0, 0]; }

export class Inputs {
  constructor(dragTarget) {
    this.held = new Set();
    this.drag = null;  // {x0, y0, x, y} in CSS px
    addEventListener("keydown", (e) => {
      if (KEYS[e.code]) { this.held.add(e.code); e.preventDefault(); }
    });
    addEventListener("keyup", (e) => { if (KEYS[e.code]) { this.held.delete(e.code); e.preventDefault(); } });
    addEventListener("blur", () => { this.held.clear(); this.drag = null; });
    dragTarget.addEventListener("pointerdown", (e) => {
      this.drag = { x0: e.clientX, y0: e.clientY, x: e.clientX, y: e.clientY };
      dragTarget.setPointerCapture(e.pointerId);
    });
    dragTarget.addEventListener("pointermove", (e) => { if (this.drag) { this.drag.x = e.clientX; this.drag.y = e.clientY; } });
    const end = () => { this.drag = null; };
    dragTarget.addEventListener("pointerup", end);
    dragTarget.addEventListener("pointercancel", end);
  }
  keyboard() {
    let x = 0, y = 0;
    for (const k of this.held) { x += KEYS[k][0]; y += KEYS[k][1]; }
    return unit(x, y);
  }
  mouse() {
    if (!this.drag) return [0, 0];
    return clip((this.drag.x - this.drag.x0) / DRAG_PX, -(this.drag.y - this.drag.y0) / DRAG_PX);
  }
  gamepad() {
    const pads = navigator.getGamepads ? navigator.getGamepads() : [];
    let x = 0, y = 0;
    for (const p of pads || []) {
      if (!p || !p.connected) continue;
      const ax = p.axes[0] || 0, ay = -(p.axes[1] || 0), m = Math.hypot(ax, ay);
      if (m > DEAD) { const s = Math.min(1, (m - DEAD) / (1 - DEAD)) / m; x += ax * s; y += ay * s; }
      const b = (i) => (p.buttons[i] && p.buttons[i].pressed ? 1 : 0);
      const [dx, dy] = unit(b(15) - b(14), b(12) - b(13));  // d-pad right-left, up-down
      x += dx; y += dy;
    }
    return clip(x, y);
  }
  // {x, y, source}: the sum of every input, clipped to the unit disc; source = the largest contribution
  read() {
    const parts = { keyboard: this.keyboard(), mouse: this.mouse(), gamepad: this.gamepad() };
    let x = 0, y = 0, source = "", best = 0;
    for (const [name, [px, py]] of Object.entries(parts)) {
      x += px; y += py;
      const m = Math.hypot(px, py);
      if (m > best) { best = m; source = name; }
    }
    [x, y] = clip(x, y);
    return { x, y, source, drag: this.drag };
  }
}
