// viewer.js - the brickvol viewer's page: shows the frames the server sends
// over its WebSocket and sends back scene changes as {"scene": {...}}
// messages (README.md, "Viewing interactively"). No framework, no build step.
'use strict';

const bv = {
  ws: null, info: null, scene: null, frames: 0, lastMeta: null, lastRefined: null, lastPng: null,
  errors: [], counts: { interactive: 0, refined: 0 }, pending: {}, sendQueued: false, zoom: 1, fpsTimes: [], gotImage: null,
  slices: {}, sliceImages: {}, sliceCounts: { interactive: 0, refined: 0 }, probe: null,
};
window.bv = bv; // for scripts and tests
window.queueSceneForTests = (fields) => { queueScene(fields); drawAxes(); };

const $ = (id) => document.getElementById(id);
const canvas = $('image'), ctx2d = canvas.getContext('2d');
const tfCanvas = $('tf'), tfCtx = tfCanvas.getContext('2d');

// Colour maps over [0, 1] (ParaView's "Cool to Warm" and matplotlib's
// "Viridis" and "Inferno" sampled, and grey), spread over the data range.
const CMAPS = {
  'Cool to Warm': [[0, 0.23, 0.299, 0.754], [0.5, 0.865, 0.865, 0.865], [1, 0.706, 0.016, 0.150]],
  'Viridis': [[0, 0.267, 0.005, 0.329], [0.125, 0.283, 0.141, 0.458], [0.25, 0.254, 0.265, 0.530],
    [0.375, 0.207, 0.372, 0.553], [0.5, 0.164, 0.471, 0.558], [0.625, 0.128, 0.567, 0.551],
    [0.75, 0.267, 0.679, 0.480], [0.875, 0.568, 0.792, 0.300], [1, 0.993, 0.906, 0.144]],
  'Inferno': [[0, 0.001, 0.000, 0.014], [0.25, 0.342, 0.062, 0.429], [0.5, 0.735, 0.216, 0.330],
    [0.75, 0.978, 0.557, 0.035], [1, 0.988, 0.998, 0.645]],
  'Grayscale': [[0, 0, 0, 0], [1, 1, 1, 1]],
};

function setStatus(text, isError) {
  const s = $('status');
  s.textContent = text;
  s.className = isError ? 'error' : '';
}

// ---- talking to the server ----

function queueScene(fields) {
  Object.assign(bv.pending, fields);
  Object.assign(bv.scene, fields);
  if (bv.sendQueued) return;
  bv.sendQueued = true;
  requestAnimationFrame(() => { // at most one message per display frame
    bv.sendQueued = false;
    if (bv.ws && bv.ws.readyState === WebSocket.OPEN && Object.keys(bv.pending).length) {
      bv.ws.send(JSON.stringify({ scene: bv.pending }));
      bv.pending = {};
    }
  });
}

function imageType(bytes) {
  if (bytes[0] === 0x89 && bytes[1] === 0x50 && bytes[2] === 0x4e && bytes[3] === 0x47) return 'image/png';
  if (bytes[0] === 0xff && bytes[1] === 0xd8) return 'image/jpeg';
  return null;
}

// An image, decoded; drawn when its text (which names its view) follows.
async function onImage(buf) {
  const bytes = new Uint8Array(buf);
  const type = imageType(bytes);
  if (!type) return;
  const blob = new Blob([bytes], { type });
  bv.gotImage = { blob, type, bmp: await createImageBitmap(blob) };
}

function drawImage(c, bmp) {
  const g = c.getContext('2d');
  g.imageSmoothingEnabled = true;
  g.fillStyle = '#000';
  g.fillRect(0, 0, c.width, c.height);
  g.drawImage(bmp, 0, 0, c.width, c.height);
}

// ---- the world's axes as the frame shows them ----

// Screen directions (right, up) of the world's x, y and z for the orbit
// camera at azimuth az and elevation el (degrees): the camera looks at the
// centre from (cos el cos az, cos el sin az, sin el); right = forward x z,
// up = right x forward (brickrender's camera, in the world before the
// volume's frame turns it).
function worldAxes(az, el) {
  const a = (az * Math.PI) / 180, e = (el * Math.PI) / 180;
  const f = [-Math.cos(e) * Math.cos(a), -Math.cos(e) * Math.sin(a), -Math.sin(e)];
  const up = Math.abs(Math.cos(e)) < 1e-9 ? [0, 1, 0] : [0, 0, 1];
  const cross = (p, q) => [p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0]];
  let r = cross(f, up);
  const n = Math.hypot(r[0], r[1], r[2]);
  r = r.map((v) => v / n);
  const u = cross(r, f);
  return [0, 1, 2].map((k) => [r[k], u[k]]);
}

function drawAxes() {
  const c = $('axes'), g = c.getContext('2d');
  if (!bv.scene || !bv.info) return;
  const names = { RAS: ['R', 'A', 'S'], LPS: ['L', 'P', 'S'] }[bv.info.space] || ['x', 'y', 'z'];
  const colours = ['#ef5350', '#66bb6a', '#42a5f5'];
  const ax = worldAxes(bv.scene.azimuth, bv.scene.elevation);
  bv.axes = ax.map((d, k) => ({ label: names[k], right: d[0], up: d[1] }));
  g.clearRect(0, 0, c.width, c.height);
  const cx = c.width / 2, cy = c.height / 2, len = c.width * 0.36;
  g.font = 'bold 12px system-ui, sans-serif';
  g.textAlign = 'center';
  g.textBaseline = 'middle';
  // the axis pointing most away from the viewer first, so nearer ones draw over it
  const order = [0, 1, 2].sort((p, q) => Math.hypot(ax[p][0], ax[p][1]) - Math.hypot(ax[q][0], ax[q][1]));
  for (const k of order) {
    const x = cx + len * ax[k][0], y = cy - len * ax[k][1];
    g.strokeStyle = colours[k];
    g.lineWidth = 2;
    g.beginPath();
    g.moveTo(cx, cy);
    g.lineTo(x, y);
    g.stroke();
    g.fillStyle = colours[k];
    g.fillText(names[k], cx + (len + 9) * ax[k][0], cy - (len + 9) * ax[k][1]);
  }
}

function onMeta(m) {
  const view = m.view || '3d', got = bv.gotImage;
  if (got && got.bmp) {
    if (view === '3d') {
      drawImage(canvas, got.bmp);
      got.bmp.close();
    } else { // kept: the overlays redraw over it
      if (bv.sliceImages[view]) bv.sliceImages[view].close();
      bv.sliceImages[view] = got.bmp;
    }
    got.bmp = null;
  }
  if (view !== '3d') return onSliceMeta(m);
  bv.frames++;
  bv.counts[m.quality] = (bv.counts[m.quality] || 0) + 1;
  bv.lastMeta = m;
  const now = performance.now();
  bv.fpsTimes.push(now);
  while (bv.fpsTimes.length && now - bv.fpsTimes[0] > 2000) bv.fpsTimes.shift();
  if (m.quality === 'refined') {
    bv.lastRefined = m;
    if (bv.gotImage && bv.gotImage.type === 'image/png') bv.lastPng = bv.gotImage.blob;
  }
  const st = m.stats || {};
  $('f-frame').textContent = m.frame;
  $('f-step').textContent = (m.time || 0) + (bv.info && bv.info.steps > 1 ? ' of ' + bv.info.steps : '');
  $('f-quality').textContent = m.quality;
  $('f-time').textContent = ((st.render_s || 0) * 1000).toFixed(1) + ' ms';
  $('f-size').textContent = m.width + '×' + m.height;
  $('f-level').textContent = m.level || 0;
  $('f-ranks').textContent = st.ranks + (st.nodes > 1 ? ' on ' + st.nodes + ' nodes' : '') +
    (st.transport ? ' (' + st.transport + ')' : '');
  $('f-samples').textContent = (st.samples || 0).toLocaleString();
  $('f-fetched').textContent = (st.bricks_fetched || 0).toLocaleString();
  $('f-fps').textContent = (bv.fpsTimes.length / 2).toFixed(1);
  setStatus(m.quality === 'refined' ? 'refined' : 'moving');
  drawAxes();
  drawPlanes();
}

function connect() {
  const token = new URLSearchParams(location.search).get('token') || '';
  const ws = new WebSocket('ws://' + location.host + '/ws?token=' + encodeURIComponent(token));
  ws.binaryType = 'arraybuffer';
  bv.ws = ws;
  let chain = Promise.resolve(); // images then their text, in order
  ws.onmessage = (ev) => {
    if (typeof ev.data !== 'string') {
      const buf = ev.data;
      chain = chain.then(() => onImage(buf));
      return;
    }
    const m = JSON.parse(ev.data);
    if (m.hello) chain = chain.then(() => onHello(m.hello, m.scene));
    else if (m.probe) chain = chain.then(() => onProbe(m.probe));
    else if (m.error) {
      bv.errors.push(m.error);
      chain = chain.then(() => setStatus(m.error, true));
    } else if (m.frame !== undefined) chain = chain.then(() => onMeta(m));
  };
  ws.onclose = () => setStatus('disconnected', true);
}

// ---- the volume and its scene ----

function onHello(info, scene) {
  bv.info = info;
  bv.scene = scene;
  bv.autoDistance = info.auto_distance;
  document.title = 'brickvol: ' + info.name;
  $('title').textContent = info.name + ' (' + info.dims.join('×') + ' ' + info.type + ')';
  const iso = $('iso');
  iso.min = info.vmin;
  iso.max = info.vmax;
  iso.step = info.type === 'f32' ? (info.vmax - info.vmin) / 1000 || 'any' : 1;
  iso.value = scene.iso;
  $('iso-out').textContent = (+scene.iso).toPrecision(4);
  $('mode').value = scene.mode;
  $('shade').checked = !!scene.shade;
  $('iso-row').hidden = scene.mode !== 'iso';
  const steps = info.steps || 1;
  $('time-row').hidden = steps < 2;
  $('time').max = steps - 1;
  $('time').value = scene.time || 0;
  $('time-out').textContent = (scene.time || 0) + ' / ' + (steps - 1);
  bv.tf = { colors: scene.tf.colors.map((p) => p.slice()), opacity: scene.tf.opacity.map((p) => p.slice()) };
  if (scene.distance > 0 && bv.autoDistance > 0) bv.zoom = scene.distance / bv.autoDistance;
  $('quad').checked = scene.layout === 'quad';
  $('grey').checked = !!scene.window;
  bv.cursor = scene.cursor || info.dims.map((n) => (n - 1) / 2);
  setLayout(scene.layout === 'quad', false);
  drawTf();
  drawAxes();
  resize();
}

function resize() {
  for (const a of 'xyz') { // the slice views: the 3-D view's size (the server renders them so)
    const c = $('slice-' + a), r = c.getBoundingClientRect();
    c.width = Math.max(16, Math.round(r.width));
    c.height = Math.max(16, Math.round(r.height));
    drawSlice(a);
  }
  const pc = $('planes'), pr = pc.getBoundingClientRect();
  pc.width = Math.max(16, Math.round(pr.width));
  pc.height = Math.max(16, Math.round(pr.height));
  drawPlanes();
  const dpr = Math.min(window.devicePixelRatio || 1, 2);
  const r = canvas.getBoundingClientRect();
  let w = Math.max(16, Math.round(r.width * dpr)), h = Math.max(16, Math.round(r.height * dpr));
  const cap = 2048; // per side, and the server's pixel limit
  const f = Math.min(1, cap / Math.max(w, h), Math.sqrt((bv.info ? bv.info.max_pixels : 4194304) / (w * h)));
  w = Math.max(16, Math.floor(w * f));
  h = Math.max(16, Math.floor(h * f));
  canvas.width = w;
  canvas.height = h;
  if (bv.scene && (bv.scene.width !== w || bv.scene.height !== h)) queueScene({ width: w, height: h });
}
window.addEventListener('resize', resize);

// ---- camera: drag orbits, wheel zooms, shift- or right-drag pans ----

let drag = null;
canvas.addEventListener('contextmenu', (e) => e.preventDefault());
canvas.addEventListener('pointerdown', (e) => {
  if (!bv.scene) return;
  drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2 };
  canvas.setPointerCapture(e.pointerId);
});
canvas.addEventListener('pointermove', (e) => {
  if (!drag) return;
  const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
  drag.x = e.clientX;
  drag.y = e.clientY;
  const sc = bv.scene;
  if (drag.pan) {
    const dist = sc.distance > 0 ? sc.distance : bv.autoDistance;
    const unit = 2 * dist * Math.tan((sc.fov * Math.PI) / 360) / canvas.getBoundingClientRect().height;
    queueScene({ pan: [sc.pan[0] - dx * unit, sc.pan[1] + dy * unit] });
  } else {
    const el = Math.max(-89.9, Math.min(89.9, sc.elevation + dy * 0.4));
    queueScene({ azimuth: sc.azimuth - dx * 0.4, elevation: el });
  }
});
canvas.addEventListener('pointerup', () => { drag = null; });
canvas.addEventListener('wheel', (e) => {
  e.preventDefault();
  if (!bv.scene || !(bv.autoDistance > 0)) return;
  bv.zoom = Math.max(0.05, Math.min(20, bv.zoom * Math.exp(e.deltaY * 0.001)));
  queueScene({ distance: bv.autoDistance * bv.zoom });
}, { passive: false });

// ---- controls ----

$('mode').addEventListener('change', (e) => {
  $('iso-row').hidden = e.target.value !== 'iso';
  queueScene({ mode: e.target.value });
});
$('iso').addEventListener('input', (e) => {
  $('iso-out').textContent = (+e.target.value).toPrecision(4);
  queueScene({ iso: +e.target.value });
});
$('quality').addEventListener('change', (e) => queueScene({ quality: e.target.value }));

// ---- time steps: the slider, play and pause ----

function setStep(t) {
  $('time').value = t;
  $('time-out').textContent = t + ' / ' + $('time').max;
  queueScene({ time: t });
}
$('time').addEventListener('input', (e) => setStep(+e.target.value));
bv.playing = null;
function playTick() { // the next step at the chosen speed; frames come at the interactive budget
  setStep((+$('time').value + 1) % (+$('time').max + 1));
  bv.playing = setTimeout(playTick, 1000 / +$('speed').value);
}
$('play').addEventListener('click', () => {
  if (bv.playing) { // paused: the step shown is refined
    clearTimeout(bv.playing);
    bv.playing = null;
    $('play').textContent = 'play';
  } else {
    $('play').textContent = 'pause';
    playTick();
  }
});
$('shade').addEventListener('change', (e) => queueScene({ shade: e.target.checked }));

for (const name of Object.keys(CMAPS)) {
  const o = document.createElement('option');
  o.value = o.textContent = name;
  $('cmap').appendChild(o);
}
$('cmap').value = 'Cool to Warm';
$('cmap').addEventListener('change', (e) => {
  const lo = bv.info.vmin, hi = bv.info.vmax;
  bv.tf.colors = CMAPS[e.target.value].map(([t, r, g, b]) => [lo + t * (hi - lo), r, g, b]);
  sendTf();
});

function sendTf() {
  drawTf();
  queueScene({ tf: { colors: bv.tf.colors, opacity: bv.tf.opacity } });
}

function download(blob, name) {
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

$('tf-save').addEventListener('click', () => {
  download(new Blob([JSON.stringify({ colors: bv.tf.colors, opacity: bv.tf.opacity }, null, 1)],
    { type: 'application/json' }), 'tf.json');
});
$('tf-load').addEventListener('change', async (e) => {
  const f = e.target.files[0];
  if (!f) return;
  try {
    const j = JSON.parse(await f.text());
    if (!Array.isArray(j.colors) || !Array.isArray(j.opacity)) throw new Error('expected "colors" and "opacity"');
    bv.tf = { colors: j.colors, opacity: j.opacity };
    sendTf();
  } catch (err) {
    setStatus(f.name + ': ' + err.message, true);
  }
  e.target.value = '';
});

$('save-png').addEventListener('click', () => {
  if (bv.lastPng) download(bv.lastPng, 'brickvol.png');
  else setStatus('no refined frame yet', true);
});
$('copy-scene').addEventListener('click', async () => {
  if (!bv.lastRefined) return setStatus('no refined frame yet', true);
  const txt = JSON.stringify(bv.lastRefined.scene, null, 1);
  const ta = $('scene-text');
  ta.value = txt;
  ta.hidden = false;
  try {
    await navigator.clipboard.writeText(txt);
    setStatus('scene copied: brickrender STORE --scene FILE reproduces it');
  } catch (err) {
    ta.select();
    setStatus('scene shown below (the clipboard is not available here)');
  }
});

// ---- the transfer-function editor: opacity points over the histogram ----

function tfX(v) { return ((v - bv.info.vmin) / (bv.info.vmax - bv.info.vmin || 1)) * tfCanvas.width; }
function tfV(x) { return bv.info.vmin + (x / tfCanvas.width) * (bv.info.vmax - bv.info.vmin); }
function aMax() { return Math.max(0.05, ...bv.tf.opacity.map((p) => p[1])) * 1.1; }
function tfY(a) { return tfCanvas.height - (a / aMax()) * tfCanvas.height; }

function drawTf() {
  const W = tfCanvas.width, H = tfCanvas.height, c = tfCtx;
  c.clearRect(0, 0, W, H);
  const g = c.createLinearGradient(0, 0, W, 0);
  for (const [v, r, gg, b] of bv.tf.colors) {
    const t = Math.max(0, Math.min(1, tfX(v) / W));
    g.addColorStop(t, `rgb(${255 * r},${255 * gg},${255 * b})`);
  }
  c.fillStyle = g;
  c.fillRect(0, H - 6, W, 6);
  const hist = bv.info.histogram, n = hist.length, top = Math.log1p(Math.max(...hist));
  c.fillStyle = '#555';
  for (let i = 0; i < n; i++) {
    const h = (Math.log1p(hist[i]) / (top || 1)) * (H - 8);
    c.fillRect((i / n) * W, H - 6 - h, W / n + 0.5, h);
  }
  c.strokeStyle = '#fff';
  c.beginPath();
  bv.tf.opacity.forEach(([v, a], i) => (i ? c.lineTo(tfX(v), tfY(a)) : c.moveTo(tfX(v), tfY(a))));
  c.stroke();
  c.fillStyle = '#fc3';
  for (const [v, a] of bv.tf.opacity) c.fillRect(tfX(v) - 3, tfY(a) - 3, 6, 6);
}

let tfDrag = -1;
function tfPoint(e) {
  const r = tfCanvas.getBoundingClientRect();
  return [((e.clientX - r.left) / r.width) * tfCanvas.width, ((e.clientY - r.top) / r.height) * tfCanvas.height];
}
function tfNearest(x, y) {
  let best = -1, bd = 64;
  bv.tf.opacity.forEach(([v, a], i) => {
    const d = (tfX(v) - x) ** 2 + (tfY(a) - y) ** 2;
    if (d < bd) { bd = d; best = i; }
  });
  return best;
}
tfCanvas.addEventListener('contextmenu', (e) => {
  e.preventDefault();
  const [x, y] = tfPoint(e), i = tfNearest(x, y);
  if (i >= 0 && bv.tf.opacity.length > 1) {
    bv.tf.opacity.splice(i, 1);
    sendTf();
  }
});
tfCanvas.addEventListener('dblclick', (e) => {
  const [x, y] = tfPoint(e);
  const v = tfV(x), a = Math.max(0, Math.min(1, ((tfCanvas.height - y) / tfCanvas.height) * aMax()));
  bv.tf.opacity.push([v, a]);
  bv.tf.opacity.sort((p, q) => p[0] - q[0]);
  sendTf();
});
tfCanvas.addEventListener('pointerdown', (e) => {
  if (e.button !== 0 || !bv.tf) return;
  const [x, y] = tfPoint(e);
  tfDrag = tfNearest(x, y);
  if (tfDrag >= 0) tfCanvas.setPointerCapture(e.pointerId);
});
tfCanvas.addEventListener('pointermove', (e) => {
  if (tfDrag < 0) return;
  const [x, y] = tfPoint(e), o = bv.tf.opacity;
  const lo = tfDrag > 0 ? o[tfDrag - 1][0] : bv.info.vmin, hi = tfDrag < o.length - 1 ? o[tfDrag + 1][0] : bv.info.vmax;
  const am = aMax();
  o[tfDrag] = [Math.max(lo, Math.min(hi, tfV(x))), Math.max(0, Math.min(1, ((tfCanvas.height - y) / tfCanvas.height) * am))];
  sendTf();
});
tfCanvas.addEventListener('pointerup', () => { tfDrag = -1; });

// ---- slices: three views through the cursor beside the 3-D view ----

const AXES = 'xyz';
function inPlane(a) { return a === 0 ? [1, 2] : a === 1 ? [0, 2] : [0, 1]; } // rows, columns
function axisName(k) {
  const codes = bv.info && bv.info.axes;
  return 'xyz'[k] + (codes && codes.length === 3 ? ' (' + codes[k] + ')' : '');
}

function setLayout(quad, send) {
  $('view').classList.toggle('quad', quad);
  for (const a of AXES) $('cell-' + a).hidden = !quad;
  $('slice-controls').hidden = !quad;
  $('planes').hidden = !quad;
  if (send) queueScene({ layout: quad ? 'quad' : '3d' });
  requestAnimationFrame(resize);
}
$('quad').addEventListener('change', (e) => setLayout(e.target.checked, true));
$('szoom').addEventListener('input', (e) => {
  const z = Math.pow(2, +e.target.value);
  $('szoom-out').textContent = z.toFixed(2);
  queueScene({ zoom: z });
});
$('grey').addEventListener('change', (e) => {
  const lo = bv.info.vmin, hi = bv.info.vmax;
  queueScene({ window: e.target.checked ? [(lo + hi) / 2, hi - lo || 1] : null });
});

// Pixel (i, j) of a slice image (its centre at o + i du + j dv) and back.
function sliceVoxel(m, i, j) { return [0, 1, 2].map((k) => m.slice.o[k] + i * m.slice.du[k] + j * m.slice.dv[k]); }
function slicePixel(m, p) {
  const a = AXES.indexOf(m.view), [u, v] = inPlane(a);
  return [(p[u] - m.slice.o[u]) / m.slice.du[u], (p[v] - m.slice.o[v]) / m.slice.dv[v]];
}
// A pointer event's position as a pixel of view a's image.
function eventPixel(a, e) {
  const m = bv.slices[a], c = $('slice-' + a), r = c.getBoundingClientRect();
  return [((e.clientX - r.left) / r.width) * m.width - 0.5, ((e.clientY - r.top) / r.height) * m.height - 0.5];
}
function clampCursor(p) { return p.map((x, k) => Math.max(0, Math.min(bv.info.dims[k] - 1, x))); }
function setCursor(p) {
  bv.cursor = clampCursor(p).map((x) => Math.round(x * 1000) / 1000);
  queueScene({ cursor: bv.cursor });
}

function onSliceMeta(m) {
  bv.slices[m.view] = m;
  bv.sliceCounts[m.quality] = (bv.sliceCounts[m.quality] || 0) + 1;
  drawSlice(m.view);
  drawPlanes();
}

// Text on a dark box, legible over any image.
function label(g, text, x, y) {
  const w = g.measureText(text).width, x0 = g.textAlign === 'right' ? x - w : x;
  const fill = g.fillStyle;
  g.fillStyle = 'rgba(0, 0, 0, 0.6)';
  g.fillRect(x0 - 2, y - 1, w + 4, 14);
  g.fillStyle = fill;
  g.fillText(text, x, y);
}

// A "nice" length (1, 2 or 5 times a power of ten) near x.
function niceLength(x) {
  const p = Math.pow(10, Math.floor(Math.log10(x))), f = x / p;
  return (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * p;
}

function drawSlice(name) {
  const m = bv.slices[name], bmp = bv.sliceImages[name], c = $('slice-' + name);
  if (!m || !bmp || !c) return;
  drawImage(c, bmp);
  const g = c.getContext('2d'), sx = c.width / m.width, sy = c.height / m.height;
  const a = AXES.indexOf(name), [u, v] = inPlane(a);
  const [ci, cj] = slicePixel(m, m.cursor);
  const x = (ci + 0.5) * sx, y = (cj + 0.5) * sy;
  g.strokeStyle = ['#ef5350', '#66bb6a', '#42a5f5'][u]; // the crosshair: the other views' planes
  g.lineWidth = 1;
  g.beginPath(); g.moveTo(x, 0); g.lineTo(x, c.height); g.stroke();
  g.strokeStyle = ['#ef5350', '#66bb6a', '#42a5f5'][v];
  g.beginPath(); g.moveTo(0, y); g.lineTo(c.width, y); g.stroke();
  g.font = '11px system-ui, sans-serif';
  g.fillStyle = '#ddd';
  g.textBaseline = 'top';
  label(g, name + ' = ' + (+m.cursor[a]).toFixed(1) + '  (level ' + m.level + ')', 6, 4);
  g.textAlign = 'right';
  label(g, axisName(u) + ' →', c.width - 6, c.height - 16);
  g.textAlign = 'left';
  g.save(); g.translate(c.width - 4, 44); g.rotate(Math.PI / 2); label(g, axisName(v) + ' →', 0, 0); g.restore();
  // the scale bar: world units per screen pixel from the slice's pixel size
  const wpp = m.slice.pixel / sx, len = niceLength(wpp * c.width / 5), px = len / wpp;
  g.fillRect(8, c.height - 12, px, 3);
  label(g, len.toPrecision(3).replace(/\.?0+$/, '') + (bv.info.space ? ' mm' : ''), 8, c.height - 26);
  drawColourBar(g, c.width - 130, 6, 100, 8);
  bv.drawn = bv.drawn || {};
  bv.drawn[name] = { crosshair: [x, y], scaleBar: { length: len, pixels: px } };
}

// The transfer function's colours (or the grey window) as a bar, with its range.
function drawColourBar(g, x, y, w, h) {
  if (!bv.tf || !bv.info) return;
  const win = bv.scene && bv.scene.window;
  const lo = win ? win[0] - win[1] / 2 : bv.info.vmin, hi = win ? win[0] + win[1] / 2 : bv.info.vmax;
  const grad = g.createLinearGradient(x, 0, x + w, 0);
  if (win) { grad.addColorStop(0, '#000'); grad.addColorStop(1, '#fff'); }
  else for (const [val, r, gg, b] of bv.tf.colors)
    grad.addColorStop(Math.max(0, Math.min(1, (val - lo) / (hi - lo || 1))), `rgb(${255 * r},${255 * gg},${255 * b})`);
  g.fillStyle = grad;
  g.fillRect(x, y, w, h);
  g.fillStyle = '#ddd';
  label(g, (+lo).toPrecision(3), x, y + h + 2);
  g.textAlign = 'right';
  label(g, (+hi).toPrecision(3), x + w, y + h + 2);
  g.textAlign = 'left';
}

// The planes' outlines over the 3-D view, where the server projected them.
function drawPlanes() {
  const c = $('planes');
  if (!c) return;
  const g = c.getContext('2d');
  g.clearRect(0, 0, c.width, c.height);
  if (!bv.scene || bv.scene.layout !== 'quad') return;
  const sx = c.width / bv.scene.width, sy = c.height / bv.scene.height;
  AXES.split('').forEach((name, k) => {
    const m = bv.slices[name];
    if (!m || !m.outline) return;
    g.strokeStyle = ['#ef5350', '#66bb6a', '#42a5f5'][k];
    g.lineWidth = 1.5;
    g.beginPath();
    m.outline.forEach(([px, py], i) => (i ? g.lineTo : g.moveTo).call(g, (px + 0.5) * sx, (py + 0.5) * sy));
    g.closePath();
    g.stroke();
  });
}

function onProbe(r) {
  bv.probe = r;
  const f = (v) => v.map((x) => (+x).toPrecision(5)).join(', ');
  $('probe').textContent = 'voxel ' + r.voxel.join(', ') + '\nworld ' + f(r.world) +
    '\nvalue ' + (r.value === null ? 'missing' : (+r.value).toPrecision(6));
}

let probeQueued = null;
function queueProbe(p) { // at most one probe per display frame
  const first = probeQueued === null;
  probeQueued = p;
  if (!first) return;
  requestAnimationFrame(() => {
    if (bv.ws && bv.ws.readyState === WebSocket.OPEN) bv.ws.send(JSON.stringify({ probe: probeQueued }));
    probeQueued = null;
  });
}

for (const name of AXES) {
  const c = $('slice-' + name), a = AXES.indexOf(name);
  let sdrag = null;
  c.addEventListener('pointerdown', (e) => {
    if (!bv.slices[name]) return;
    sdrag = { start: eventPixel(name, e), last: eventPixel(name, e), moved: false, cursor: bv.cursor.slice() };
    c.setPointerCapture(e.pointerId);
  });
  c.addEventListener('pointermove', (e) => {
    const m = bv.slices[name];
    if (!m) return;
    const [i, j] = eventPixel(name, e);
    const p = sliceVoxel(m, i, j);
    if (p.every((x, k) => x >= -0.5 && x <= bv.info.dims[k] - 0.5)) queueProbe(p);
    if (!sdrag) return;
    if (Math.hypot(i - sdrag.start[0], j - sdrag.start[1]) > 3) sdrag.moved = true;
    if (!sdrag.moved) return;
    const di = i - sdrag.last[0], dj = j - sdrag.last[1];
    sdrag.last = [i, j];
    // the content follows the pointer: the cursor (the views' centre) moves the other way
    setCursor(bv.cursor.map((x, k) => x - di * m.slice.du[k] - dj * m.slice.dv[k]));
  });
  c.addEventListener('pointerup', (e) => {
    if (sdrag && !sdrag.moved && bv.slices[name]) { // a click: the planes go through that point
      const [i, j] = eventPixel(name, e);
      setCursor(sliceVoxel(bv.slices[name], i, j));
    }
    sdrag = null;
  });
  c.addEventListener('wheel', (e) => { // a voxel of level 0 per notch along the view's axis
    e.preventDefault();
    if (!bv.info) return;
    const p = bv.cursor.slice();
    p[a] += e.deltaY > 0 ? 1 : -1;
    setCursor(p);
  }, { passive: false });
}

connect();
