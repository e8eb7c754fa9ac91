// Pictures drawn in the page from a capture's arrays: relighting, the error against the
// ground truth, depth as a point cloud in 3D.
import { el } from './dom.js';

/** Unit normals of an H x W x 3 map; null where the map is empty (outside the object). */
function unitAt(n, i) {
  const x = n[3 * i], y = n[3 * i + 1], z = n[3 * i + 2];
  const l = Math.hypot(x, y, z);
  return l > 0.5 ? [x / l, y / l, z / l] : null;
}

// Relighting: a virtual light dragged over the object (or moved with the arrow keys),
// shaded from the normals (Lambertian, uniform albedo).
export function relightView(nmap) {
  const [h, w] = nmap.shape;
  const canvas = el('canvas', { class: 'view', id: 'relight', width: w, height: h, tabindex: 0,
    'aria-label': 'Relighting: drag or use the arrow keys to move the light' });
  const ctx = canvas.getContext('2d', { willReadFrequently: true });
  const img = ctx.createImageData(w, h);
  const light = { x: -0.4, y: 0.4 };
  const draw = () => {
    const r2 = light.x * light.x + light.y * light.y;
    const l = [light.x, light.y, Math.sqrt(Math.max(0, 1 - r2))];
    for (let i = 0; i < w * h; i++) {
      const n = unitAt(nmap.data, i);
      const p = 4 * i;
      if (!n) { img.data[p] = img.data[p + 1] = img.data[p + 2] = 0; img.data[p + 3] = 255; continue; }
      const s = Math.max(0, n[0] * l[0] + n[1] * l[1] + n[2] * l[2]);
      const v = Math.round(255 * Math.pow(0.04 + 0.9 * s, 1 / 2.2));
      img.data[p] = v; img.data[p + 1] = v; img.data[p + 2] = Math.min(255, v + 8); img.data[p + 3] = 255;
    }
    ctx.putImageData(img, 0, 0);
    canvas.dataset.light = light.x.toFixed(2) + ',' + light.y.toFixed(2);
    label.textContent = 'Light at x ' + light.x.toFixed(2) + ', y ' + light.y.toFixed(2) + ' (drag, or arrow keys)';
  };
  const set = (x, y) => {
    const r = Math.hypot(x, y);
    const k = r > 0.98 ? 0.98 / r : 1;
    light.x = x * k; light.y = y * k;
    draw();
  };
  const fromPointer = (e) => {
    const b = canvas.getBoundingClientRect();
    set(((e.clientX - b.left) / b.width) * 2 - 1, 1 - ((e.clientY - b.top) / b.height) * 2);
  };
  let dragging = false;
  canvas.addEventListener('pointerdown', (e) => { dragging = true; canvas.setPointerCapture(e.pointerId); fromPointer(e); });
  canvas.addEventListener('pointermove', (e) => { if (dragging) fromPointer(e); });
  canvas.addEventListener('pointerup', () => { dragging = false; });
  canvas.addEventListener('keydown', (e) => {
    const d = { ArrowLeft: [-0.1, 0], ArrowRight: [0.1, 0], ArrowUp: [0, 0.1], ArrowDown: [0, -0.1] }[e.key];
    if (!d) return;
    e.preventDefault();
    set(light.x + d[0], light.y + d[1]);
  });
  const label = el('figcaption', { id: 'relight-label' });
  draw();
  return el('figure', { class: 'card' }, el('h2', {}, 'Relight'), canvas, label);
}

/** A colour for an angular error: blue (0) through green and yellow to red (30 deg and more). */
function errColour(deg) {
  const t = Math.min(1, deg / 30);
  const stops = [[49, 54, 149], [69, 117, 180], [116, 173, 209], [254, 224, 144], [244, 109, 67], [165, 0, 38]];
  const f = t * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(f));
  const u = f - i;
  return stops[i].map((a, j) => Math.round(a + (stops[i + 1][j] - a) * u));
}

// The angular error against the ground truth, per pixel, with its mean and median.
export function errorView(nmap, gt, reported) {
  const [h, w] = nmap.shape;
  const canvas = el('canvas', { class: 'view', id: 'error-map', width: w, height: h, role: 'img' });
  const ctx = canvas.getContext('2d', { willReadFrequently: true });
  const img = ctx.createImageData(w, h);
  const errs = [];
  for (let i = 0; i < w * h; i++) {
    const a = unitAt(nmap.data, i);
    const b = unitAt(gt.data, i);
    const p = 4 * i;
    img.data[p + 3] = 255;
    if (!a || !b) continue;
    const d = Math.acos(Math.max(-1, Math.min(1, a[0] * b[0] + a[1] * b[1] + a[2] * b[2]))) * 180 / Math.PI;
    errs.push(d);
    const col = errColour(d);
    img.data[p] = col[0]; img.data[p + 1] = col[1]; img.data[p + 2] = col[2];
  }
  ctx.putImageData(img, 0, 0);
  const mean = errs.reduce((s, x) => s + x, 0) / Math.max(1, errs.length);
  const sorted = errs.slice().sort((x, y) => x - y);
  const median = sorted.length ? (sorted.length % 2 ? sorted[(sorted.length - 1) / 2] : (sorted[sorted.length / 2 - 1] + sorted[sorted.length / 2]) / 2) : 0;
  canvas.dataset.mean = mean.toFixed(4);
  canvas.dataset.pixels = String(errs.length);
  canvas.setAttribute('aria-label', 'Angular error map, mean ' + mean.toFixed(2) + ' degrees');
  const scale = el('div', { class: 'legend' }, [0, 10, 20, 30].map((d) => {
    const c = errColour(d);
    return el('span', {}, el('i', { style: 'background:rgb(' + c.join(',') + ')' }), d + (d === 30 ? '°+' : '°'));
  }));
  return el('figure', { class: 'card' }, el('h2', {}, 'Error against the ground truth'), canvas, scale,
    el('figcaption', { id: 'error-stats' }, 'mean ' + mean.toFixed(2) + '°, median ' + median.toFixed(2) + '° over ' + errs.length + ' pixels' +
      (reported && typeof reported.mean_deg === 'number' ? ' (the daemon reported ' + reported.mean_deg.toFixed(2) + '°)' : '')));
}

// Depth as a point cloud in 3D, orbited by dragging (or the arrow keys), zoomed by the wheel.
export function depthView(depth, nmap, model) {
  const [h, w] = depth.shape;
  const cam = model && model.camera;
  const pts = [];
  const step = Math.max(1, Math.ceil(Math.sqrt((w * h) / 90000)));
  for (let r = 0; r < h; r += step) {
    for (let c = 0; c < w; c += step) {
      const i = r * w + c;
      const d = depth.data[i];
      if (!(d > 0) || !Number.isFinite(d)) continue;
      let x, y;
      if (cam && cam.model === 'pinhole') { x = (c + 0.5 - cam.cx) / cam.fx * d; y = -(r + 0.5 - cam.cy) / cam.fy * d; }
      else { const s = cam && cam.mm_per_pixel ? cam.mm_per_pixel : 1; x = (c + 0.5 - w / 2) * s; y = -(r + 0.5 - h / 2) * s; }
      pts.push([x, y, -d, unitAt(nmap.data, i) || [0, 0, 1]]);
    }
  }
  const size = 420;
  const canvas = el('canvas', { class: 'view', id: 'depth-view', width: size, height: size, tabindex: 0,
    'aria-label': '3D view of the depth: drag or use the arrow keys to turn it' });
  const caption = el('figcaption', {}, pts.length + ' points' + (cam ? ', millimetres' : ', pixel units'));
  const box = el('figure', { class: 'card' }, el('h2', {}, 'Depth in 3D'), canvas, caption);
  if (!pts.length) { caption.textContent = 'The depth map is empty.'; return box; }
  // Each point is drawn as a square as wide as its pixel's footprint, so the surface closes.
  const spacing = step * (cam && cam.model === 'pinhole' ? (pts[0] ? -pts[0][2] : 1) / cam.fx : (cam && cam.mm_per_pixel) || 1);
  const centre = [0, 1, 2].map((k) => pts.reduce((s, p) => s + p[k], 0) / pts.length);
  const radius = Math.max(...pts.map((p) => Math.hypot(p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]))) || 1;
  const view = { yaw: 0.5, pitch: 0.6, zoom: 1 };
  const ctx = canvas.getContext('2d', { willReadFrequently: true });
  const img = ctx.createImageData(size, size);
  const zbuf = new Float32Array(size * size);
  const draw = () => {
    img.data.fill(0);
    for (let i = 3; i < img.data.length; i += 4) img.data[i] = 255;
    zbuf.fill(-Infinity);
    const cy = Math.cos(view.yaw), sy = Math.sin(view.yaw), cp = Math.cos(view.pitch), sp = Math.sin(view.pitch);
    const k = (size * 0.45 * view.zoom) / radius;
    const spot = Math.max(2, Math.min(12, Math.ceil(k * spacing * 1.3)));
    for (const [px, py, pz, n] of pts) {
      const x0 = px - centre[0], y0 = py - centre[1], z0 = pz - centre[2];
      // Turn about y (yaw), then about x (pitch): the camera looks down -z of the view.
      const x1 = cy * x0 + sy * z0, z1 = -sy * x0 + cy * z0;
      const y2 = cp * y0 - sp * z1, z2 = sp * y0 + cp * z1;
      const nx = cy * n[0] + sy * n[2], nz1 = -sy * n[0] + cy * n[2];
      const ny = cp * n[1] - sp * nz1, nz = sp * n[1] + cp * nz1;
      const shade = Math.max(0, 0.35 * nx + 0.45 * ny + 0.82 * nz);
      const v = Math.round(255 * Math.pow(0.08 + 0.9 * shade, 1 / 2.2));
      const sx = Math.round(size / 2 + x1 * k - spot / 2), syy = Math.round(size / 2 - y2 * k - spot / 2);
      for (let dy = 0; dy < spot; dy++) {
        for (let dx = 0; dx < spot; dx++) {
          const X = sx + dx, Y = syy + dy;
          if (X < 0 || Y < 0 || X >= size || Y >= size) continue;
          const j = Y * size + X;
          if (z2 <= zbuf[j]) continue;
          zbuf[j] = z2;
          img.data[4 * j] = v; img.data[4 * j + 1] = Math.round(v * 0.93); img.data[4 * j + 2] = Math.round(v * 0.85);
        }
      }
    }
    ctx.putImageData(img, 0, 0);
    canvas.dataset.view = view.yaw.toFixed(2) + ',' + view.pitch.toFixed(2);
  };
  let last = null;
  canvas.addEventListener('pointerdown', (e) => { last = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
  canvas.addEventListener('pointermove', (e) => {
    if (!last) return;
    view.yaw += (e.clientX - last[0]) * 0.01;
    view.pitch = Math.max(-1.5, Math.min(1.5, view.pitch + (e.clientY - last[1]) * 0.01));
    last = [e.clientX, e.clientY];
    draw();
  });
  canvas.addEventListener('pointerup', () => { last = null; });
  canvas.addEventListener('wheel', (e) => { e.preventDefault(); view.zoom = Math.max(0.3, Math.min(6, view.zoom * Math.exp(-e.deltaY * 0.001))); draw(); }, { passive: false });
  canvas.addEventListener('keydown', (e) => {
    const d = { ArrowLeft: [-0.15, 0], ArrowRight: [0.15, 0], ArrowUp: [0, -0.15], ArrowDown: [0, 0.15] }[e.key];
    if (!d) return;
    e.preventDefault();
    view.yaw += d[0];
    view.pitch = Math.max(-1.5, Math.min(1.5, view.pitch + d[1]));
    draw();
  });
  draw();
  return box;
}

// Reconstruct: a DiLiGenT folder (or its files) dropped or chosen, uploaded, solved, kept.
