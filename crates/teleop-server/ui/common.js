// conformal-teleop web UI: what every mode shares (the API, plots, the scene,
// the joystick, the keys). No build step, no network beyond this server; classic
// scripts loaded in order by index.html (common.js, teleop.js, label.js, app.js).
'use strict';

const $ = (id) => document.getElementById(id);
const TOKEN = new URLSearchParams(location.search).get('token');
const DEADZONE = 0.15;
const RATE_HZ = 10;
const HISTORY = 300;
let currentMode = 'teleop';

async function api(method, path, body) {
  const headers = { 'Content-Type': 'application/json' };
  if (TOKEN) headers.Authorization = 'Bearer ' + TOKEN;
  const r = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  const j = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error((j.code ? j.code + ': ' : '') + (j.message || r.statusText));
  return j;
}
// An unbounded value (sent as null) is infinite; one too small for d decimals is shown in exponent form.
const fmt = (v, d = 4) => (v === null || v === undefined || !isFinite(v)) ? '∞'
  : (v !== 0 && Math.abs(v) < 0.5 * 10 ** -d) ? Number(v).toExponential(1) : Number(v).toFixed(d);
function msg(el, text, isError) { el.textContent = text; el.classList.toggle('error', !!isError); }

// ---------- canvas helpers ----------
function fit(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(canvas.clientWidth * dpr));
  const h = Math.max(1, Math.round(canvas.clientHeight * dpr));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  const ctx = canvas.getContext('2d');
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return { ctx, w: canvas.clientWidth, h: canvas.clientHeight };
}

// A world rectangle [x0, x1] x [y0, y1] mapped into the canvas, aspect kept.
function frame(w, h, x0, x1, y0, y1, pad = 18) {
  const s = Math.min((w - 2 * pad) / (x1 - x0), (h - 2 * pad) / (y1 - y0));
  const ox = (w - s * (x1 - x0)) / 2, oy = (h - s * (y1 - y0)) / 2;
  return { s, px: (x) => ox + (x - x0) * s, py: (y) => h - oy - (y - y0) * s };
}

function linePlot(canvas, series, opts = {}) {
  const { ctx, w, h } = fit(canvas);
  ctx.clearRect(0, 0, w, h);
  const L = 44, R = 10, T = 10, B = 20;
  let lo = opts.min ?? Infinity, hi = opts.max ?? -Infinity;
  let n = 0;
  for (const s of series) for (const v of s.data) if (v !== null && isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); n = Math.max(n, s.data.length); }
  for (const s of series) n = Math.max(n, s.data.length);
  if (opts.hline !== undefined) { lo = Math.min(lo, opts.hline); hi = Math.max(hi, opts.hline); }
  if (!isFinite(lo) || !isFinite(hi)) { lo = 0; hi = 1; }
  if (hi - lo < 1e-12) { hi = lo + 1; }
  const pad = (hi - lo) * 0.08; lo -= opts.min !== undefined ? 0 : pad; hi += pad;
  const X = (i) => L + (w - L - R) * (n <= 1 ? 0 : i / (Math.max(n, 2) - 1));
  const Y = (v) => T + (h - T - B) * (1 - (v - lo) / (hi - lo));
  ctx.strokeStyle = '#dde1e8'; ctx.fillStyle = '#5d6678'; ctx.font = '11px system-ui'; ctx.lineWidth = 1;
  for (let k = 0; k <= 4; k++) {
    const v = lo + (hi - lo) * k / 4, y = Y(v);
    ctx.beginPath(); ctx.moveTo(L, y); ctx.lineTo(w - R, y); ctx.stroke();
    ctx.fillText(Math.abs(v) < 1e-3 && v !== 0 ? v.toExponential(1) : v.toFixed(3), 2, y + 4);
  }
  if (opts.hline !== undefined) {
    ctx.strokeStyle = '#c0392b'; ctx.setLineDash([6, 4]); ctx.lineWidth = 1.5;
    ctx.beginPath(); ctx.moveTo(L, Y(opts.hline)); ctx.lineTo(w - R, Y(opts.hline)); ctx.stroke(); ctx.setLineDash([]);
    ctx.fillStyle = '#c0392b'; ctx.fillText(opts.hlineLabel || 'beta', w - R - 34, Y(opts.hline) - 4);
  }
  if (opts.flags) {
    ctx.fillStyle = 'rgba(192,57,43,.18)';
    opts.flags.forEach((f, i) => { if (f) ctx.fillRect(X(i) - 1.5, T, 3, h - T - B); });
  }
  let lx = L + 6;
  for (const s of series) {
    if (opts.infTop) { // unbounded (null) values: a tick at the top edge
      ctx.fillStyle = s.color;
      s.data.forEach((v, i) => { if (v !== undefined && (v === null || !isFinite(v))) ctx.fillRect(X(i) - 1, T, 2, 6); });
    }
    ctx.strokeStyle = s.color; ctx.lineWidth = 2; ctx.beginPath();
    let pen = false;
    s.data.forEach((v, i) => {
      if (v === undefined) return; // no sample (a step without a label): the line bridges it
      if (v === null || !isFinite(v)) { pen = false; return; }
      const y = Math.max(T, Math.min(h - B, Y(v)));
      if (pen) ctx.lineTo(X(i), y); else ctx.moveTo(X(i), y);
      pen = true;
    });
    ctx.stroke();
    ctx.fillStyle = s.color; ctx.fillText(s.label, lx, h - 5); lx += ctx.measureText(s.label).width + 16;
  }
  canvas.dataset.points = String(n);
}

function intervalPlot(canvas, d) {
  const { ctx, w, h } = fit(canvas);
  ctx.clearRect(0, 0, w, h);
  if (!d) {
    ctx.fillStyle = '#8c96aa'; ctx.font = '13px system-ui'; ctx.textAlign = 'center';
    ctx.fillText('No step yet', w / 2, h / 2);
    ctx.textAlign = 'start'; canvas.dataset.points = '0'; return;
  }
  const A = d.action.length, L = 34, R = 12, T = 8, B = 18;
  let m = 1e-9;
  for (let j = 0; j < A; j++) for (const v of [d.action[j], d.lower[j], d.upper[j]]) if (v !== null && isFinite(v)) m = Math.max(m, Math.abs(v));
  m *= 1.1;
  const X = (v) => L + (w - L - R) * (0.5 + 0.5 * Math.max(-1, Math.min(1, v / m)));
  const rowH = (h - T - B) / A;
  ctx.font = '11px system-ui';
  ctx.strokeStyle = '#8c96aa'; ctx.beginPath(); ctx.moveTo(X(0), T); ctx.lineTo(X(0), h - B); ctx.stroke();
  for (let j = 0; j < A; j++) {
    const y = T + rowH * (j + 0.5);
    ctx.fillStyle = '#5d6678'; ctx.fillText('a' + j, 4, y + 4);
    const lo = d.lower[j], up = d.upper[j];
    const bounded = lo !== null && up !== null && isFinite(lo) && isFinite(up);
    ctx.fillStyle = d.flagged ? 'rgba(192,57,43,.30)' : 'rgba(36,87,197,.25)';
    const x0 = bounded ? X(lo) : L, x1 = bounded ? X(up) : w - R;
    ctx.fillRect(x0, y - rowH * 0.32, Math.max(2, x1 - x0), rowH * 0.64);
    ctx.fillStyle = '#1d2330'; ctx.fillRect(X(d.action[j]) - 1.5, y - rowH * 0.4, 3, rowH * 0.8);
    if (!bounded) { ctx.fillStyle = '#c0392b'; ctx.fillText('unbounded', w - R - 60, y + 4); }
  }
  ctx.fillStyle = '#5d6678';
  ctx.fillText('-' + m.toExponential(1), L, h - 4);
  ctx.fillText('+' + m.toExponential(1), w - R - 48, h - 4);
  ctx.fillText(d.unit || 'rad / step', X(0) - 24, h - 4);
  canvas.dataset.points = String(A);
}

// ---------- scene drawing ----------
const TOP = { x0: -0.25, x1: 1.05, y0: -0.6, y1: 0.6 };   // top view: world y drawn to the left
const SIDE = { x0: -0.25, x1: 1.05, z0: -0.05, z1: 0.95 };

// The 3-D views (view3d.js, an ES module that loads after this script).
const views3d = {};
function view3d(id) {
  if (!views3d[id] && window.View3D && window.View3D.create) {
    views3d[id] = window.View3D.create($(id));
    if ($(id).dataset.webgl === '0') $(id).parentElement.classList.add('nowebgl');
  }
  return views3d[id];
}

// The arm of mode `prefix` ('t' or 'l'): top and side projections and the 3-D view.
function drawArm(prefix, env, scene) {
  const v = view3d(prefix + '-3d');
  if (v) v.update({ links: scene.links || null, trail: scene.trail || [], ahead: scene.ahead || [], flagged: !!scene.flagged, env: env || {} });
  for (const [c, isTop] of [[$(prefix + '-top'), true], [$(prefix + '-side'), false]]) {
    const { ctx, w, h } = fit(c);
    ctx.clearRect(0, 0, w, h);
    // top view: screen-x = -y, screen-y = x; side view: screen-x = x, screen-y = z.
    const f = isTop ? frame(w, h, -TOP.y1, -TOP.y0, TOP.x0, TOP.x1) : frame(w, h, SIDE.x0, SIDE.x1, SIDE.z0, SIDE.z1);
    const P = (p) => isTop ? [f.px(-p[1]), f.py(p[0])] : [f.px(p[0]), f.py(p[2])];
    // grid
    ctx.strokeStyle = '#eceff3'; ctx.lineWidth = 1;
    for (let v = -1; v <= 1.01; v += 0.1) {
      ctx.beginPath();
      if (isTop) { ctx.moveTo(f.px(v), 0); ctx.lineTo(f.px(v), h); ctx.moveTo(0, f.py(v)); ctx.lineTo(w, f.py(v)); }
      else { ctx.moveTo(f.px(v), 0); ctx.lineTo(f.px(v), h); ctx.moveTo(0, f.py(v)); ctx.lineTo(w, f.py(v)); }
      ctx.stroke();
    }
    if (!isTop) { ctx.strokeStyle = '#8c96aa'; ctx.lineWidth = 2; ctx.beginPath(); ctx.moveTo(0, f.py(0)); ctx.lineTo(w, f.py(0)); ctx.stroke(); }
    // objects
    if (env && env.goals) {
      for (const g of env.goals) {
        const col = g.label.includes('blue') || g.object[1] > 0 ? '#2f6fdb' : '#d2453b';
        const [ox, oy] = P([g.object[0], g.object[1], 0.03]);
        ctx.fillStyle = col; ctx.globalAlpha = 0.85;
        ctx.beginPath(); ctx.arc(ox, oy, Math.max(5, 0.035 * f.s), 0, 7); ctx.fill(); ctx.globalAlpha = 1;
        const [tx, ty] = P(g.target);
        ctx.strokeStyle = col; ctx.lineWidth = 1.5; ctx.beginPath(); ctx.arc(tx, ty, 6, 0, 7); ctx.stroke();
      }
    }
    if (env && env.mug) {
      const m = env.mug;
      ctx.fillStyle = '#a0652e';
      if (isTop) { const [mx, my] = P([m.object[0], m.object[1], 0]); ctx.beginPath(); ctx.arc(mx, my, m.radius * f.s, 0, 7); ctx.fill(); }
      else { const [mx] = P([m.object[0], 0, 0]); ctx.fillRect(mx - m.radius * f.s, f.py(0.1), 2 * m.radius * f.s, f.py(0) - f.py(0.1)); }
    }
    if (env && env.grasps) {
      ctx.strokeStyle = '#a0652e'; ctx.lineWidth = 1.5;
      for (const g of env.grasps) { const [tx, ty] = P(g.target); ctx.beginPath(); ctx.arc(tx, ty, 6, 0, 7); ctx.stroke(); }
    }
    // trail and path ahead
    const strokePath = (pts, color, dash) => {
      if (!pts || pts.length < 2) return;
      ctx.strokeStyle = color; ctx.lineWidth = 2; ctx.setLineDash(dash || []);
      ctx.beginPath(); pts.forEach((p, i) => { const [x, y] = P(p); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); }); ctx.stroke();
      ctx.setLineDash([]);
    };
    strokePath(scene.trail, 'rgba(29,35,48,.35)');
    strokePath(scene.ahead, '#e08a00', [5, 4]);
    // links
    if (scene.links) {
      ctx.strokeStyle = '#3b4456'; ctx.lineWidth = 6; ctx.lineCap = 'round'; ctx.lineJoin = 'round';
      ctx.beginPath(); scene.links.forEach((p, i) => { const [x, y] = P(p); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); }); ctx.stroke();
      ctx.fillStyle = '#fff'; ctx.strokeStyle = '#3b4456'; ctx.lineWidth = 1.5;
      scene.links.slice(0, -1).forEach((p) => { const [x, y] = P(p); ctx.beginPath(); ctx.arc(x, y, 3.5, 0, 7); ctx.fill(); ctx.stroke(); });
      const ee = scene.links[scene.links.length - 1];
      const [ex, ey] = P(ee);
      ctx.fillStyle = scene.flagged ? '#c0392b' : '#1f8a4c';
      ctx.beginPath(); ctx.arc(ex, ey, 7, 0, 7); ctx.fill();
    }
    ctx.fillStyle = '#5d6678'; ctx.font = '11px system-ui';
    ctx.fillText(isTop ? '↑ x   ← y   (0.1 m grid)' : '→ x   ↑ z   (0.1 m grid)', 8, 14);
  }
}

function drawGrid(canvas, env, scene) {
  const { ctx, w, h } = fit(canvas);
  ctx.clearRect(0, 0, w, h);
  if (!env) return;
  const n = env.size, cell = Math.min(w, h) / n, ox = (w - cell * n) / 2, oy = (h - cell * n) / 2;
  const CX = (x) => ox + x * cell, CY = (y) => oy + (n - 1 - y) * cell;
  for (let y = 0; y < n; y++) for (let x = 0; x < n; x++) {
    ctx.fillStyle = env.rows[y][x] === '#' ? '#3b4456' : '#fbfcfd';
    ctx.fillRect(CX(x), CY(y), cell - 0.5, cell - 0.5);
  }
  ctx.fillStyle = '#1f8a4c'; ctx.fillRect(CX(env.goal[0]) + 2, CY(env.goal[1]) + 2, cell - 4, cell - 4);
  if (scene.trail) {
    ctx.fillStyle = 'rgba(36,87,197,.25)';
    for (const c of scene.trail) ctx.fillRect(CX(c[0]) + cell * 0.3, CY(c[1]) + cell * 0.3, cell * 0.4, cell * 0.4);
  }
  if (scene.ahead) {
    ctx.strokeStyle = '#e08a00'; ctx.setLineDash([4, 3]); ctx.lineWidth = 2; ctx.beginPath();
    scene.ahead.forEach((c, i) => { const x = CX(c[0]) + cell / 2, y = CY(c[1]) + cell / 2; if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    ctx.stroke(); ctx.setLineDash([]);
  }
  if (scene.cell) {
    const x = CX(scene.cell[0]) + cell / 2, y = CY(scene.cell[1]) + cell / 2;
    ctx.fillStyle = scene.flagged ? '#c0392b' : '#2457c5';
    ctx.beginPath(); ctx.arc(x, y, cell * 0.4, 0, 7); ctx.fill();
    if (scene.move) {
      ctx.strokeStyle = '#e08a00'; ctx.lineWidth = 3; ctx.beginPath();
      ctx.moveTo(x, y); ctx.lineTo(x + scene.move[0] * cell, y - scene.move[1] * cell); ctx.stroke();
    }
  }
}

// ---------- joystick widget ----------
function joystick(canvas, opts) {
  const st = { x: 0, y: 0, marker: null, dragging: false };
  const toUnit = (e) => {
    const r = canvas.getBoundingClientRect();
    let x = ((e.clientX - r.left) / r.width) * 2 - 1, y = -(((e.clientY - r.top) / r.height) * 2 - 1);
    const m = Math.hypot(x, y); if (m > 1) { x /= m; y /= m; }
    return [x, y];
  };
  const draw = () => {
    const { ctx, w, h } = fit(canvas);
    const c = w / 2, R = w / 2 - 6;
    ctx.clearRect(0, 0, w, h);
    if (R < 10) return; // hidden
    ctx.fillStyle = '#eef0f4'; ctx.beginPath(); ctx.arc(c, c, R, 0, 7); ctx.fill();
    ctx.strokeStyle = '#c7cdd8'; ctx.lineWidth = 1;
    ctx.beginPath(); ctx.arc(c, c, R * DEADZONE, 0, 7); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(c - R, c); ctx.lineTo(c + R, c); ctx.moveTo(c, c - R); ctx.lineTo(c, c + R); ctx.stroke();
    ctx.fillStyle = '#5d6678'; ctx.font = '10px system-ui'; ctx.fillText('+x', c - 6, 14); ctx.fillText('+y', 4, c - 4);
    if (st.marker) { ctx.fillStyle = 'rgba(224,138,0,.8)'; ctx.beginPath(); ctx.arc(c + st.marker[0] * R, c - st.marker[1] * R, 7, 0, 7); ctx.fill(); }
    ctx.fillStyle = '#2457c5'; ctx.beginPath(); ctx.arc(c + st.x * R, c - st.y * R, Math.max(10, R * 0.18), 0, 7); ctx.fill();
  };
  canvas.addEventListener('pointerdown', (e) => {
    const [x, y] = toUnit(e);
    if (opts.onClick) { st.marker = [x, y]; draw(); opts.onClick(x, y); return; }
    st.dragging = true; canvas.setPointerCapture(e.pointerId); st.x = x; st.y = y; draw();
  });
  canvas.addEventListener('pointermove', (e) => { if (st.dragging) { [st.x, st.y] = toUnit(e); draw(); } });
  const up = () => { if (st.dragging) { st.dragging = false; st.x = 0; st.y = 0; draw(); } };
  canvas.addEventListener('pointerup', up); canvas.addEventListener('pointercancel', up);
  st.draw = draw; st.set = (x, y) => { st.x = x; st.y = y; draw(); };
  draw();
  return st;
}

// ---------- shared state ----------
const keys = new Set();
let catalog = null;
const envById = (id) => catalog && catalog.envs.find((e) => e.id === id);

window.addEventListener('keydown', (e) => {
  if (e.target.tagName === 'INPUT' || e.target.tagName === 'SELECT') return;
  const k = e.key.length === 1 ? e.key.toLowerCase() : e.key;
  if (['ArrowUp', 'ArrowDown', 'ArrowLeft', 'ArrowRight', ' ', 'w', 'a', 's', 'd', 'Enter'].includes(k)) e.preventDefault();
  if (!keys.has(k)) { keys.add(k); onKeyPress(k); }
});
window.addEventListener('keyup', (e) => keys.delete(e.key.length === 1 ? e.key.toLowerCase() : e.key));
window.addEventListener('blur', () => keys.clear());

function keyVector() {
  let x = 0, y = 0; // x: forward (up key), y: left (left key)
  if (keys.has('ArrowUp') || keys.has('w')) x += 1;
  if (keys.has('ArrowDown') || keys.has('s')) x -= 1;
  if (keys.has('ArrowLeft') || keys.has('a')) y += 1;
  if (keys.has('ArrowRight') || keys.has('d')) y -= 1;
  const m = Math.hypot(x, y); return m > 0 ? [x / m, y / m] : [0, 0];
}

function gamepadVector() {
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  for (const p of pads) {
    if (!p || p.axes.length < 2) continue;
    $('t-pad').textContent = 'gamepad: ' + p.id.slice(0, 28);
    const gx = p.axes[0], gy = p.axes[1], m = Math.hypot(gx, gy);
    if (m < DEADZONE) return [0, 0];
    const k = Math.min(1, (m - DEADZONE) / (1 - DEADZONE)) / m;
    return [-gy * k, -gx * k]; // stick up = +x (forward), stick left = +y
  }
  return null;
}
