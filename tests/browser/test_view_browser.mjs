// test_view_browser.mjs BRICKRENDER STORE.bv OUT_DIR - the viewer's page in a
// real browser (Debian's chromium, headless, driven by puppeteer-core): the
// first frame shows the volume; a drag turns the camera and changes the
// picture, with interactive frames while dragging and a refined one after;
// the colour map and the mode change the picture; on a store of time steps
// the slider shows another step and play advances the steps, pause refines
// the step shown; with the quad layout, three slices show the volume, a
// click in one moves the others' planes there, the wheel scrolls a plane, a
// drag pans, the value under the pointer is read out, and the planes show in
// the 3-D view; "copy scene" gives the
// scene of the refined frame; "save PNG" downloads a PNG; a screenshot of
// the page shows the volume. Exits 1 on the first failed check.
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import puppeteer from 'puppeteer-core';

const [brickrender, store, outDir] = process.argv.slice(2);
if (!brickrender || !store || !outDir) {
  console.error('usage: test_view_browser.mjs BRICKRENDER STORE.bv OUT_DIR');
  process.exit(2);
}
fs.mkdirSync(outDir, { recursive: true });
const CHROMIUM = process.env.BV_CHROMIUM || '/usr/bin/chromium';

function check(cond, what) {
  if (!cond) throw new Error('check failed: ' + what);
  console.log('ok - ' + what);
}

function startServer() {
  return new Promise((resolve, reject) => {
    const p = spawn(brickrender, [store, '--serve', '0', '--token', 'browsertest123', '--threads', '2'],
      { stdio: ['ignore', 'pipe', 'inherit'] });
    let out = '';
    const timer = setTimeout(() => reject(new Error('no URL from brickrender within 20 s')), 20000);
    p.stdout.on('data', (b) => {
      out += b;
      const m = out.match(/http:\/\/[0-9.]+:[0-9]+\/\?token=\w+/);
      if (m) {
        clearTimeout(timer);
        resolve({ proc: p, url: m[0] });
      }
    });
    p.on('exit', (code) => reject(new Error('brickrender exited early: ' + code)));
  });
}

// Waits until fn (run in the page) returns a truthy value.
async function until(page, fn, arg, what, ms = 20000) {
  try {
    return await page.waitForFunction(fn, { timeout: ms, polling: 50 }, arg);
  } catch (e) {
    throw new Error('timed out waiting for ' + what);
  }
}

// The canvas' pixels: how many are not black, and a hash.
const pixels = (page) => page.evaluate(() => {
  const c = document.getElementById('image');
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let lit = 0, h = 2166136261;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i] + d[i + 1] + d[i + 2] > 30) lit++;
    h = Math.imul(h ^ (d[i] + 3 * d[i + 1] + 7 * d[i + 2]), 16777619) >>> 0;
  }
  return { lit, total: d.length / 4, hash: h };
});

const refinedAfter = (page, n, what) =>
  until(page, (k) => window.bv.lastRefined && window.bv.lastRefined.frame > k && window.bv.lastMeta.quality === 'refined',
    n, what);

let server, browser, failed = false;
try {
  server = await startServer();
  browser = await puppeteer.launch({
    executablePath: CHROMIUM, headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--disable-dev-shm-usage'],
  });
  const page = await browser.newPage();
  await page.setViewport({ width: 1000, height: 640, deviceScaleFactor: 1 });
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  await page.goto(server.url, { waitUntil: 'load' });

  // the first frame
  await until(page, () => window.bv.lastRefined !== null, null, 'the first refined frame');
  await until(page, () => window.bv.lastRefined.width === document.getElementById('image').width &&
    window.bv.lastRefined.height === document.getElementById('image').height, null, 'a refined frame of the canvas\' size');
  const p0 = await pixels(page);
  check(p0.lit > 0.05 * p0.total, `the first frame shows the volume (${p0.lit} of ${p0.total} pixels lit)`);
  const sz = await page.evaluate(() => [window.bv.lastRefined.width, window.bv.lastRefined.height,
    document.getElementById('image').width, document.getElementById('image').height]);
  check(sz[0] === sz[2] && sz[1] === sz[3], `the refined image has the canvas' size (${sz[0]}x${sz[1]})`);

  // drag: the camera turns, interactive frames come, then a refined one
  const az0 = await page.evaluate(() => window.bv.scene.azimuth);
  const n0 = await page.evaluate(() => window.bv.lastRefined.frame);
  const i0 = await page.evaluate(() => window.bv.counts.interactive);
  const box = await (await page.$('#image')).boundingBox();
  const cx = box.x + box.width / 2, cy = box.y + box.height / 2;
  await page.mouse.move(cx, cy);
  await page.mouse.down();
  for (let i = 1; i <= 30; i++) {
    await page.mouse.move(cx + 6 * i, cy + 2 * i);
    await new Promise((r) => setTimeout(r, 30));
  }
  await page.mouse.up();
  await refinedAfter(page, n0, 'a refined frame after the drag');
  const az1 = await page.evaluate(() => window.bv.scene.azimuth);
  const seen = (await page.evaluate(() => window.bv.counts.interactive)) - i0;
  check(Math.abs(az1 - az0) > 10, `the drag turned the camera (azimuth ${az0} -> ${az1.toFixed(1)})`);
  check(seen > 0, `interactive frames arrived while dragging (${seen})`);
  const refinedScene = await page.evaluate(() => window.bv.lastRefined.scene);
  check(Math.abs(refinedScene.azimuth - az1) < 1e-9, 'the refined frame is of the view the drag left');
  const p1 = await pixels(page);
  check(p1.hash !== p0.hash && p1.lit > 0.05 * p1.total, 'the picture changed with the camera');
  // the world's axes drawn as the camera shows them: from +x at the horizon, +y points right,
  // +z up and x at the viewer
  const na = await page.evaluate(() => window.bv.lastRefined.frame);
  await page.evaluate(() => window.queueSceneForTests({ azimuth: 0, elevation: 0 }));
  await refinedAfter(page, na, 'a refined frame seen from +x');
  const axes = await page.evaluate(() => window.bv.axes);
  const inked = await page.evaluate(() => {
    const c = document.getElementById('axes'), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    for (let i = 3; i < d.length; i += 4) n += d[i] > 0;
    return n;
  });
  check(axes.map((a) => a.label).join('') === 'xyz' && Math.abs(axes[1].right - 1) < 1e-9 &&
    Math.abs(axes[2].up - 1) < 1e-9 && Math.hypot(axes[0].right, axes[0].up) < 1e-9 && inked > 50,
  `the axes show y to the right and z up from +x (${JSON.stringify(axes)}, ${inked} pixels)`);
  await page.evaluate(() => window.queueSceneForTests({ azimuth: 90, elevation: 30 }));
  const ax2 = await page.evaluate(() => window.bv.axes);
  check(Math.abs(ax2[0].right + 1) < 1e-9 && Math.abs(ax2[1].right) < 1e-9,
    `from +y, x points left (${JSON.stringify(ax2)})`);

  // the colour map
  const n1 = await page.evaluate(() => window.bv.lastRefined.frame);
  await page.select('#cmap', 'Viridis');
  await refinedAfter(page, n1, 'a refined frame after the colour map changed');
  const tf = await page.evaluate(() => window.bv.lastRefined.scene.tf.colors.length);
  const p2 = await pixels(page);
  check(tf === 9 && p2.hash !== p1.hash, 'the Viridis colour map reached the server and the picture');

  // an opacity point dragged in the editor
  const n2 = await page.evaluate(() => window.bv.lastRefined.frame);
  const op0 = await page.evaluate(() => JSON.stringify(window.bv.tf.opacity));
  const tb = await (await page.$('#tf')).boundingBox();
  await page.mouse.click(tb.x + tb.width * 0.5, tb.y + tb.height * 0.3, { clickCount: 2 });
  await refinedAfter(page, n2, 'a refined frame after an opacity point was added');
  const op1 = await page.evaluate(() => JSON.stringify(window.bv.lastRefined.scene.tf.opacity));
  check(op1 !== op0, 'the added opacity point reached the server');

  // the mode
  const n3 = await page.evaluate(() => window.bv.lastRefined.frame);
  await page.select('#mode', 'mip');
  await refinedAfter(page, n3, 'a refined frame in MIP mode');
  const mode = await page.evaluate(() => window.bv.lastRefined.scene.mode);
  const p3 = await pixels(page);
  check(mode === 'mip' && p3.hash !== p2.hash && p3.lit > 0.05 * p3.total, 'MIP mode shows a different picture');

  // time steps: the slider, then play and pause
  const steps = await page.evaluate(() => window.bv.info.steps);
  const shown = await page.evaluate(() => !document.getElementById('time-row').hidden);
  check(steps === 6 && shown, `the time row shows the store's steps (${steps})`);
  const n4 = await page.evaluate(() => window.bv.lastRefined.frame);
  await page.$eval('#time', (el) => { el.value = 4; el.dispatchEvent(new Event('input')); });
  await until(page, (k) => window.bv.lastRefined.frame > k && window.bv.lastRefined.scene.time === 4 &&
    window.bv.lastMeta.quality === 'refined', n4, 'a refined frame of step 4');
  const p4 = await pixels(page);
  const fig = await page.evaluate(() => document.getElementById('f-step').textContent);
  check(p4.hash !== p3.hash && fig === '4 of 6', `the slider shows step 4 (figures: '${fig}'), a different picture`);
  await page.select('#speed', '10');
  const i4 = await page.evaluate(() => window.bv.counts.interactive);
  await page.click('#play');
  const seenSteps = new Set();
  for (let k = 0; k < 40; k++) {
    seenSteps.add(await page.evaluate(() => window.bv.lastMeta.time));
    await new Promise((r) => setTimeout(r, 50));
  }
  await page.click('#play');
  const i5 = await page.evaluate(() => window.bv.counts.interactive);
  check(seenSteps.size >= 3 && i5 > i4, `playing advanced the steps (frames of ${seenSteps.size} steps, ${i5 - i4} interactive)`);
  const at = await page.evaluate(() => +document.getElementById('time').value);
  const n5 = await page.evaluate(() => window.bv.lastRefined.frame);
  await until(page, (a) => window.bv.lastRefined.frame > a[0] && window.bv.lastRefined.scene.time === a[1] &&
    window.bv.lastMeta.quality === 'refined', [n5, at], 'a refined frame of the step paused at');
  check(true, `paused at step ${at}: refined`);

  // copy scene
  await page.click('#copy-scene');
  await until(page, () => document.getElementById('scene-text').value.length > 0, null, 'the scene text');
  const copied = await page.evaluate(() => document.getElementById('scene-text').value);
  const last = await page.evaluate(() => window.bv.lastRefined.scene);
  check(JSON.stringify(JSON.parse(copied)) === JSON.stringify(last), '"copy scene" gives the refined frame\'s scene');
  fs.writeFileSync(path.join(outDir, 'scene.json'), copied);

  // save PNG: a download of the refined frame
  const dl = path.join(outDir, 'downloads');
  fs.rmSync(dl, { recursive: true, force: true });
  fs.mkdirSync(dl, { recursive: true });
  const cdp = await page.createCDPSession();
  await cdp.send('Browser.setDownloadBehavior', { behavior: 'allow', downloadPath: dl });
  await page.click('#save-png');
  let png = null;
  for (let i = 0; i < 100 && !png; i++) {
    await new Promise((r) => setTimeout(r, 100));
    const f = path.join(dl, 'brickvol.png');
    if (fs.existsSync(f) && fs.statSync(f).size > 0) png = fs.readFileSync(f);
  }
  check(png && png[0] === 0x89 && png.toString('ascii', 1, 4) === 'PNG' && png.readUInt32BE(16) === last.width,
    '"save PNG" downloads the refined frame as a PNG of its width');

  // a screenshot of the page, checked for the volume in it
  const shot = path.join(outDir, 'viewer.png');
  await page.screenshot({ path: shot });
  const b64 = fs.readFileSync(shot).toString('base64');
  const lit = await page.evaluate(async (src) => {
    const img = new Image();
    img.src = 'data:image/png;base64,' + src;
    await img.decode();
    const c = document.createElement('canvas');
    c.width = img.width;
    c.height = img.height;
    const g = c.getContext('2d');
    g.drawImage(img, 0, 0);
    const d = g.getImageData(0, 0, Math.floor(img.width * 0.6), img.height).data; // the image area
    let n = 0;
    for (let i = 0; i < d.length; i += 4) if (d[i] + d[i + 1] + d[i + 2] > 30) n++;
    return n / (d.length / 4);
  }, b64);
  check(lit > 0.05, `the screenshot shows the volume (${(100 * lit).toFixed(1)} % of the image area lit)`);

  // slices: the quad layout, linked views
  await page.click('#quad');
  const sliceDone = (want) => until(page, (w) => 'xyz'.split('').every((a) => {
    const m = window.bv.slices[a];
    return m && m.quality === 'refined' && m.width === document.getElementById('image').width &&
      (!w || m.cursor.every((c, k) => Math.abs(c - w[k]) < 1e-6));
  }), want, 'refined slices' + (want ? ' through ' + want.map((c) => c.toFixed(2)).join(',') : ''));
  await sliceDone(null);
  const litOf = (id) => page.evaluate((i) => {
    const c = document.getElementById(i), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    for (let k = 0; k < d.length; k += 4) n += d[k] + d[k + 1] + d[k + 2] > 30;
    return n / (d.length / 4);
  }, id);
  for (const a of 'xyz') {
    const l = await litOf('slice-' + a);
    check(l > 0.05, `the slice across ${a} shows the volume (${(100 * l).toFixed(1)} % lit)`);
  }
  const planesInk = await litOf('planes');
  check(planesInk > 0.001, `the planes' outlines show in the 3-D view (${(100 * planesInk).toFixed(2)} %)`);
  const d0 = await page.evaluate(() => ({ drawn: window.bv.drawn.z, w: document.getElementById('slice-z').width,
    h: document.getElementById('slice-z').height }));
  check(Math.abs(d0.drawn.crosshair[0] - d0.w / 2) < 2 && Math.abs(d0.drawn.crosshair[1] - d0.h / 2) < 2 &&
    d0.drawn.scaleBar.pixels > 5 && d0.drawn.scaleBar.pixels < d0.w,
  `the z view: the crosshair at its centre, a scale bar of ${d0.drawn.scaleBar.length} (${d0.drawn.scaleBar.pixels.toFixed(0)} px)`);
  // a click in the z view moves the x and y planes to that point
  const zb = await (await page.$('#slice-z')).boundingBox();
  const want = await page.evaluate((fr) => {
    const m = window.bv.slices.z, c = document.getElementById('slice-z');
    const i = fr[0] * m.width - 0.5, j = fr[1] * m.height - 0.5;
    return [0, 1, 2].map((k) => Math.max(0, Math.min(window.bv.info.dims[k] - 1,
      Math.round((m.slice.o[k] + i * m.slice.du[k] + j * m.slice.dv[k]) * 1000) / 1000)));
  }, [0.3, 0.35]);
  await page.mouse.click(zb.x + 0.3 * zb.width, zb.y + 0.35 * zb.height);
  await sliceDone(want);
  const xs = await page.evaluate(() => [window.bv.slices.x.cursor[0], window.bv.slices.y.cursor[1]]);
  check(Math.abs(xs[0] - want[0]) < 1e-6 && Math.abs(xs[1] - want[1]) < 1e-6,
    `a click in the z view moved the x and y planes to x=${want[0]}, y=${want[1]}`);
  // the wheel scrolls the z plane by a voxel per notch
  await page.mouse.move(zb.x + 0.5 * zb.width, zb.y + 0.5 * zb.height);
  const z0 = want[2];
  for (let k = 0; k < 3; k++) {
    await page.mouse.wheel({ deltaY: 100 });
    await new Promise((r) => setTimeout(r, 60));
  }
  const wz = [want[0], want[1], Math.min(z0 + 3, (await page.evaluate(() => window.bv.info.dims[2])) - 1)];
  await sliceDone(wz);
  check(true, `the wheel scrolled the z plane from ${z0} to ${wz[2]}`);
  // the value, voxel and world point under the pointer
  await page.mouse.move(zb.x + 0.45 * zb.width, zb.y + 0.55 * zb.height);
  await until(page, () => window.bv.probe !== null, null, 'a probe answer');
  const pr = await page.evaluate(() => [window.bv.probe, document.getElementById('probe').textContent]);
  check(pr[0].voxel.length === 3 && pr[0].voxel[2] === Math.round(wz[2]) && /voxel .*\nworld .*\nvalue /.test(pr[1]),
    `the readout under the pointer: ${pr[1].replace(/\n/g, '; ')}`);
  // a drag in the y view pans: the cursor moves within the y plane
  const yb = await (await page.$('#slice-y')).boundingBox();
  const c0 = await page.evaluate(() => window.bv.cursor.slice());
  await page.mouse.move(yb.x + 0.5 * yb.width, yb.y + 0.5 * yb.height);
  await page.mouse.down();
  for (let k = 1; k <= 10; k++) {
    await page.mouse.move(yb.x + 0.5 * yb.width + 3 * k, yb.y + 0.5 * yb.height);
    await new Promise((r) => setTimeout(r, 20));
  }
  await page.mouse.up();
  const c1 = await page.evaluate(() => window.bv.cursor.slice());
  await sliceDone(c1);
  check(c1[0] < c0[0] && Math.abs(c1[1] - c0[1]) < 1e-9, `a drag in the y view panned (x ${c0[0]} -> ${c1[0]})`);
  await page.screenshot({ path: path.join(outDir, 'viewer-slices.png') });
  await page.click('#quad');
  check(errors.length === 0, 'no script errors on the page' + (errors.length ? ': ' + errors.join('; ') : ''));
} catch (e) {
  console.error('not ok - ' + e.message);
  failed = true;
} finally {
  if (browser) await browser.close();
  if (server) {
    const exited = new Promise((r) => server.proc.once('exit', (code) => r(code)));
    server.proc.kill('SIGINT');
    const code = await Promise.race([exited, new Promise((r) => setTimeout(() => r('timeout'), 10000))]);
    if (code !== 0) {
      console.error('not ok - brickrender --serve exited with ' + code + ' after SIGINT');
      failed = true;
    } else {
      console.log('ok - brickrender --serve exits 0 on SIGINT');
    }
  }
}
process.exit(failed ? 1 : 0);
