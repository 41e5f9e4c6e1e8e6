// Stick figures on a 2-D canvas: bone end positions (metres, CMU axes: Y up,
// +Z forward, +X the subject's left) seen through an orbit camera.
"use strict";

// A skeleton as the page draws it: parents, left/right twins and sides.
class Skeleton {
  constructor(bones, parents, twins) {
    this.bones = bones;
    this.parents = parents;
    this.twins = twins;
    this.count = bones.length;
    this.index = Object.fromEntries(bones.map((b, k) => [b, k]));
    // a bone whose twin is another bone is on a side; its name says which
    this.side = bones.map((b, k) => (twins[k] === k ? 0 : b[0] === "l" ? 1 : -1));
  }
}

// A clip's poses: one Float32Array of samples × bones × 3, a sample every
// `step` frames (long clips come decimated, so the page stays light).
class Poses {
  constructor(name, fps, skeleton, data, frames = null, step = 1) {
    this.name = name;
    this.fps = fps;
    this.skeleton = skeleton;
    this.data = data;
    this.step = step;
    this.samples = Math.floor(data.length / (skeleton.count * 3));
    this.frames = frames || this.samples * step;
  }

  // the pose at frame t (the nearest sample)
  frame(t) {
    const n = this.skeleton.count * 3;
    const k = Math.min(this.samples - 1, Math.max(0, Math.round(t / this.step)));
    return this.data.subarray(k * n, (k + 1) * n);
  }

  // The pose at frame t turned about the vertical so that the hips' left
  // direction is +X (the body faces +Z), centred over the root: how the
  // spectrum sees it (heading-free). Mirrored: left and right swapped and
  // reflected through the body's sagittal plane, Ψ*.
  bodyFrame(t, mirrored = false) {
    const sk = this.skeleton;
    const p = this.frame(t);
    const out = new Float32Array(p.length);
    const lh = sk.index.lhipjoint, rh = sk.index.rhipjoint;
    let phi = 0;
    if (lh !== undefined && rh !== undefined) {
      phi = Math.atan2(p[3 * lh + 2] - p[3 * rh + 2], p[3 * lh] - p[3 * rh]);
    }
    const c = Math.cos(phi), s = Math.sin(phi);
    const rx = p[0], rz = p[2];
    for (let k = 0; k < sk.count; k++) {
      const from = mirrored ? sk.twins[k] : k;
      const x = p[3 * from] - rx, y = p[3 * from + 1], z = p[3 * from + 2] - rz;
      const bx = x * c + z * s;
      out[3 * k] = mirrored ? -bx : bx;
      out[3 * k + 1] = y;
      out[3 * k + 2] = -x * s + z * c;
    }
    return out;
  }

  // The camera yaw that looks the body at frame t in the face: its forward
  // direction is left × up = (−lz, 0, lx) for the hips' left vector (lx, ·, lz).
  heading(t) {
    const sk = this.skeleton;
    const p = this.frame(t);
    const lh = sk.index.lhipjoint, rh = sk.index.rhipjoint;
    if (lh === undefined || rh === undefined) return 0;
    const lx = p[3 * lh] - p[3 * rh], lz = p[3 * lh + 2] - p[3 * rh + 2];
    return Math.atan2(-lz, lx);
  }
}

// An orbit camera: yaw about +Y, pitch above the ground, metres per view.
class OrbitCamera {
  constructor(yaw = 0.6, pitch = 0.2, span = 2.4) {
    this.yaw = yaw;
    this.pitch = pitch;
    this.span = span;            // metres shown from the bottom to the top of the canvas
    this.target = [0, 0.9, 0];
  }

  // right, up and towards-viewer unit vectors
  basis() {
    const cy = Math.cos(this.yaw), sy = Math.sin(this.yaw);
    const cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
    const back = [sy * cp, sp, cy * cp];           // from the target to the eye
    const right = [cy, 0, -sy];                    // (0,1,0) × back, normalised
    const up = [back[1] * right[2] - back[2] * right[1],
                back[2] * right[0] - back[0] * right[2],
                back[0] * right[1] - back[1] * right[0]];
    return { right, up, back };
  }

  // Drag to turn, wheel to zoom.
  attach(canvas, redraw) {
    let last = null;
    canvas.addEventListener("pointerdown", (e) => { last = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
    canvas.addEventListener("pointerup", () => { last = null; });
    canvas.addEventListener("pointermove", (e) => {
      if (!last) return;
      this.yaw -= (e.clientX - last[0]) * 0.01;
      this.pitch = Math.max(-0.2, Math.min(1.45, this.pitch + (e.clientY - last[1]) * 0.01));
      last = [e.clientX, e.clientY];
      redraw();
    });
    canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      this.span = Math.max(0.8, Math.min(12, this.span * Math.exp(e.deltaY * 0.001)));
      redraw();
    }, { passive: false });
  }
}

const FIGURE_INK = { left: "#1f5fbf", right: "#d0451b", middle: "#333333" };

// Draw one pose (Float32Array bones × 3) on a canvas. Bones are the segments
// from each parent's end to the bone's end; nearer ones are drawn last.
function drawFigure(canvas, pose, skeleton, camera, options = {}) {
  const ctx = canvas.getContext("2d");
  const w = canvas.width, h = canvas.height;
  const { right, up, back } = camera.basis();
  const scale = h / camera.span;
  const [tx, ty, tz] = camera.target;
  const project = (x, y, z) => {
    const dx = x - tx, dy = y - ty, dz = z - tz;
    return [w / 2 + (dx * right[0] + dy * right[1] + dz * right[2]) * scale,
            h / 2 - (dx * up[0] + dy * up[1] + dz * up[2]) * scale,
            dx * back[0] + dy * back[1] + dz * back[2]];
  };
  ctx.save();
  ctx.fillStyle = options.background || "#fbfbf8";
  ctx.fillRect(0, 0, w, h);
  if (options.ground !== false) drawGround(ctx, project, tx, tz, options.groundSize || 3);
  const pts = [];
  for (let k = 0; k < skeleton.count; k++) pts.push(project(pose[3 * k], pose[3 * k + 1], pose[3 * k + 2]));
  const order = [];
  for (let k = 1; k < skeleton.count; k++) order.push(k);
  order.sort((a, b) => (pts[a][2] + pts[skeleton.parents[a]][2]) - (pts[b][2] + pts[skeleton.parents[b]][2]));
  const width = Math.max(2, h / 110);
  ctx.lineCap = "round";
  for (const k of order) {
    const a = pts[skeleton.parents[k]], b = pts[k];
    const side = skeleton.side[k];
    ctx.strokeStyle = side > 0 ? FIGURE_INK.left : side < 0 ? FIGURE_INK.right : FIGURE_INK.middle;
    ctx.lineWidth = width;
    ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
  }
  const head = skeleton.index.head, neck = skeleton.index.upperneck;
  if (head !== undefined && neck !== undefined) {
    const a = pts[neck], b = pts[head];
    ctx.fillStyle = "#f3e2c7";
    ctx.strokeStyle = FIGURE_INK.middle;
    ctx.lineWidth = width * 0.7;
    ctx.beginPath();
    ctx.arc((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, 0.1 * scale, 0, 2 * Math.PI);
    ctx.fill(); ctx.stroke();
  }
  ctx.fillStyle = FIGURE_INK.middle;
  for (let k = 0; k < skeleton.count; k++) {
    if (k === head || k === neck) continue;  // inside the head
    ctx.beginPath(); ctx.arc(pts[k][0], pts[k][1], width * 0.55, 0, 2 * Math.PI); ctx.fill();
  }
  if (options.caption) {
    ctx.fillStyle = "#222";
    ctx.font = `${Math.max(11, Math.round(h / 22))}px sans-serif`;
    ctx.fillText(options.caption, 6, Math.max(14, Math.round(h / 16)));
  }
  ctx.restore();
}

// A 0.5 m grid on the floor (y = 0) around the target, and the world axes' directions.
function drawGround(ctx, project, cx, cz, size) {
  const step = 0.5;
  const x0 = Math.floor((cx - size) / step) * step, z0 = Math.floor((cz - size) / step) * step;
  ctx.strokeStyle = "#dcdcd4";
  ctx.lineWidth = 1;
  for (let k = 0; k <= (2 * size) / step; k++) {
    const x = x0 + k * step, z = z0 + k * step;
    let a = project(x, 0, z0), b = project(x, 0, z0 + 2 * size);
    ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
    a = project(x0, 0, z); b = project(x0 + 2 * size, 0, z);
    ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
  }
}
