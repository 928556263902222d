// conformal-teleop web UI: no build step, no network beyond this server.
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
      s.data.forEach((v, i) => { if (v === null || !isFinite(v)) ctx.fillRect(X(i) - 1, T, 2, 6); });
    }
    ctx.strokeStyle = s.color; ctx.lineWidth = 2; ctx.beginPath();
    let pen = false;
    s.data.forEach((v, i) => {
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

// ---------- teleoperate ----------
const T = { session: null, env: null, joints: null, cell: null, links: null, ee: null, trail: [], busy: false,
  hist: { u: [], alpha: [], lambda: [], flags: [] }, last: null, stopped: false, nFlags: 0, nCovered: 0, nSteps: 0,
  // Ask for help: the open question (a flagged decision awaiting the person's answer), the answer
  // still in force for the run of flagged steps it was given in, "show me" steering, and where
  // the standing intended action comes from (decided / person / query).
  // holding: null, or the answer ('accept' or a goal) in force for the current run of flagged steps.
  query: null, holding: null, showMe: null, intentSource: 'decided', queries: null };
const tJoy = joystick($('t-joy'), {});

function tInput() {
  const pad = gamepadVector();
  let v = keyVector(), src = 'keyboard';
  if (v[0] === 0 && v[1] === 0) {
    if (tJoy.dragging) {
      // stick up = +x, stick left = +y; deadzone as for a gamepad
      const jx = tJoy.y, jy = -tJoy.x, m = Math.hypot(jx, jy);
      v = m < DEADZONE ? [0, 0] : [jx * (m - DEADZONE) / (1 - DEADZONE) / m, jy * (m - DEADZONE) / (1 - DEADZONE) / m]; src = 'mouse';
    } else if (pad) { v = pad; src = 'gamepad'; } else src = 'none';
  } else if (!tJoy.dragging) tJoy.set(-v[1], v[0]);
  $('t-src').textContent = v[0] || v[1] ? src : 'none';
  $('t-u').textContent = v[0].toFixed(2) + ', ' + v[1].toFixed(2);
  return v;
}
window.addEventListener('keyup', () => { if (!tJoy.dragging) tJoy.set(0, 0); });

function fillSelect(sel, items, label, value) {
  sel.innerHTML = '';
  for (const it of items) { const o = document.createElement('option'); o.value = value(it); o.textContent = label(it); sel.appendChild(o); }
}

function updateModelList() {
  const env = envById($('t-env').value);
  const models = (catalog.models || []).filter((m) => m.env === env.id || (env.kind === 'arm' && m.state_dim === 7 && m.env.startsWith('arm')));
  const sorted = models.sort((a, b) => (a.env === env.id ? 0 : 1) - (b.env === env.id ? 0 : 1));
  fillSelect($('t-model'), sorted.length ? sorted : [{ name: '(none found: type a path below)', path: '' }], (m) => m.name, (m) => m.path);
  $('t-scale').value = env.kind === 'grid' ? '1' : '0.03';
  const targets = [{ label: 'none: accept the robot\'s action', target: null }]
    .concat((env.goals || []).map((g) => ({ label: g.label + ' goal', short: g.label[0].toUpperCase() + g.label.slice(1) + ' goal', answer: 'goal:' + g.label, target: g.target })))
    .concat((env.grasps || []).map((g) => ({ label: 'mug ' + g.label, short: 'The ' + g.label, answer: 'grasp:' + g.label, target: g.target })));
  T.targets = targets;
  fillSelect($('t-intent'), targets, (t) => t.label, (t) => String(targets.indexOf(t)));
  $('t-intent').disabled = env.kind !== 'arm';
}

function tResetRobot() {
  const env = T.env || envById($('t-env').value);
  T.trail = []; T.stopped = false; T.holding = null;
  // An open question or show-me is dropped: its decision stays pending on the server
  // and the next decide supersedes it (nothing is logged for it).
  T.showMe = null; $('t-done').classList.add('hidden');
  if (T.query) { closeQuery(); setStatus(T.session ? 'ok' : 'idle', T.session ? 'Ready: push the joystick' : 'Start a session'); }
  if (env.kind === 'arm') { T.joints = env.home.slice(); T.cell = null; } else { T.cell = env.start.slice(); T.joints = null; }
  refreshArm();
}

async function refreshArm() {
  const env = T.env || envById($('t-env').value);
  $('t-views').className = 'views ' + env.kind;
  if (env.kind === 'arm') {
    const r = await api('POST', '/v1/ui/fk', { joints: T.joints });
    T.links = r.links; T.ee = r.ee; T.trail.push(r.ee); if (T.trail.length > 400) T.trail.shift();
  } else if (T.cell) { T.trail.push(T.cell.slice()); if (T.trail.length > 400) T.trail.shift(); }
  drawTeleop();
}

function drawTeleop() {
  const env = T.env || (catalog && envById($('t-env').value));
  if (!env) return;
  if (env.kind === 'arm') drawArm('t', env, { links: T.links, trail: T.trail, flagged: T.stopped });
  else drawGrid($('t-grid'), env, { cell: T.cell, trail: T.trail, flagged: T.stopped, move: T.lastMove });
  const beta = T.session ? T.session.settings.beta : Number($('t-beta').value);
  linePlot($('p-u'), [{ data: T.hist.u, color: '#2457c5', label: 'U_t (ticks at top: unbounded)' }], { hline: beta, min: 0, flags: T.hist.flags, infTop: true });
  linePlot($('p-al'), [{ data: T.hist.alpha, color: '#1f8a4c', label: 'alpha_t' }, { data: T.hist.lambda, color: '#e08a00', label: 'lambda_t' }], {});
  intervalPlot($('p-int'), T.last);
}

async function tStart() {
  const env = envById($('t-env').value);
  const model = $('t-model-path').value.trim() || $('t-model').value;
  if (!model) { msg($('t-msg'), 'Choose a controller (run `cteleop reproduce --quick` for out/models, or type a path).', true); return; }
  try {
    const s = await api('POST', '/v1/sessions', { user: $('t-user').value.trim() || 'guest', model,
      method: $('t-method').value, alpha: Number($('t-alpha').value), beta: Number($('t-beta').value) });
    const want = env.kind === 'arm' ? 7 : 2;
    if (s.state_dim !== want) throw new Error(`controller expects a ${s.state_dim}-dim state, ${env.label} has ${want}`);
    // Everything of the old session goes before the first await, so that no
    // step of the new one starts from the old robot.
    closeQuery(); T.showMe = null; $('t-done').classList.add('hidden'); T.holding = null;
    T.session = s; T.env = env; T.hist = { u: [], alpha: [], lambda: [], flags: [] }; T.last = null;
    T.nFlags = 0; T.nCovered = 0; T.nSteps = 0; T.queries = null;
    T.intentSource = Number($('t-intent').value) > 0 ? 'person' : 'decided';
    tResetRobot();
    showFeedback(null);
    $('m-beta').textContent = fmt(s.settings.beta, 3); $('m-method').textContent = s.method;
    for (const m of ['m-u', 'm-alpha', 'm-lambda', 'm-flags', 'm-cov', 'm-queries', 'm-spq']) $(m).textContent = '–';
    $('t-step').textContent = String(s.steps);
    msg($('t-msg'), `Session ${s.session} (${s.method}, ${s.steps} earlier steps). Drive with the arrow keys.`);
    setStatus('ok', 'Ready: push the joystick');
    document.body.dataset.sessionEnv = env.id;
    document.activeElement && document.activeElement.blur();
    await refreshQueries();
    document.body.dataset.sessionStarted = String(Number(document.body.dataset.sessionStarted || 0) + 1);
  } catch (e) {
    // One session per user and controller keeps its method: say what to do.
    const conflict = /^settings_conflict/.test(e.message);
    msg($('t-msg'), conflict ? `${e.message}. This user's calibration with this controller is kept with the method it began with: pick that method, or type a new user name for a fresh session.` : e.message, true);
  }
}

// Which method the session starts with, and why (the measurement is in the
// report of `cteleop reproduce`, docs/ui.md); exact ACQR one click away.
function methodNote() {
  const m = $('t-method').value, el = $('t-method-note');
  el.innerHTML = '';
  if (m === catalog.live_default) {
    el.append(`${m}: bounded intervals from the first step, chosen by measurement on the authors' data and ours. Exact ACQR, the paper's method, cannot bound any interval until it has seen about 1/alpha steps.`);
    const b = document.createElement('button'); b.className = 'ghost'; b.id = 't-use-exact'; b.textContent = 'Use exact ACQR';
    b.addEventListener('click', () => { $('t-method').value = 'acqr'; methodNote(); });
    el.append(' ', b);
  } else {
    el.append(`${m}${m === 'acqr' ? ': the paper\'s method; the first steps are unbounded (flagged) until enough scores are in.' : '.'} `);
    const b = document.createElement('button'); b.className = 'ghost'; b.textContent = 'Back to ' + catalog.live_default;
    b.addEventListener('click', () => { $('t-method').value = catalog.live_default; methodNote(); });
    el.append(b);
  }
}

function setStatus(kind, text) { const el = $('t-status'); el.className = 'status ' + kind; el.dataset.state = kind; el.textContent = text; }

// The intended action of a person heading for `target` at the joystick's speed
// (u = 10 x end-effector step): the joint step towards it (server-side DLS).
async function intentTowards(target, input) {
  const r = await api('POST', '/v1/ui/intent', { joints: T.joints, target, step: Math.hypot(input[0], input[1]) / 10 });
  return r.action;
}

// "Show me": the stick steers the end effector itself (up = +x, left = +y).
function shownTarget(input) {
  const m = Math.hypot(input[0], input[1]) || 1, ee = T.ee || [0, 0, 0];
  return [ee[0] + input[0] / m, ee[1] + input[1] / m, ee[2]];
}

// One step: decide -> (flagged and "stop" on: ask the person) -> apply -> feedback with the intended action.
async function tStep(input, intendedOverride) {
  if (!T.session || T.busy || T.query) return;
  T.busy = true;
  try {
    const sess = T.session, env = T.env, id = sess.session;
    const state = env.kind === 'arm' ? T.joints : T.cell;
    const d = await api('POST', `/v1/sessions/${id}/decide`, { state, input });
    if (T.session !== sess) return;
    if (!d.flagged) T.holding = null;
    const stop = $('t-stop').checked;
    if (T.showMe && env.kind === 'arm') {
      // Steering: the shown motion is what the person meant, and the arm does it.
      const intended = await intentTowards(shownTarget(input), input);
      await tFinish(d, input, intended, 'query', true, null, true);
      return;
    }
    if (d.flagged && stop && !T.holding && !intendedOverride) {
      openQuery(d, input);
      return;
    }
    let intended = d.action.slice(), moves = !d.flagged || !stop;
    if (env.kind === 'arm') {
      const goal = T.targets && T.targets[Number($('t-intent').value) || 0];
      if (goal && goal.target) intended = await intentTowards(goal.target, input);
      // After an answer, the arm does what the person said through that run of flagged
      // steps: the goal's step, or (for "go on as it decided") the decided action.
      if (d.flagged && T.holding) moves = true;
      await tFinish(d, input, intended, T.intentSource, moves, null, d.flagged && T.holding === 'goal');
    } else {
      const use = intendedOverride || roundMove(d.action);
      await tFinish(d, input, use.slice(), intendedOverride ? 'person' : 'decided', true, null);
    }
  } catch (e) { msg($('t-msg'), e.message, true); } finally { T.busy = false; }
}

// Feedback of decision `d` with `intended`, then the robot moves (by the decided
// action, or by the intended one where the person said what they meant).
async function tFinish(d, input, intended, source, moves, query, followIntended) {
  const sess = T.session, env = T.env;
  const body = { action: intended, t: d.t, source };
  if (query) body.query = query;
  const s = await api('POST', `/v1/sessions/${sess.session}/feedback`, body);
  T.fedBack = d; // acknowledged: this decision is no longer pending
  if (T.session !== sess) return;
  const accepted = !!query && query.answer === 'accept';
  // The arm follows the intended action at an answer, through the flagged run it holds for, and while shown.
  const byIntent = followIntended || (!!query && !accepted);
  let moved = false;
  if (env.kind === 'arm') {
    if (moves) { const a = byIntent ? intended : d.action; T.joints = T.joints.map((q, j) => q + a[j]); moved = true; }
  } else {
    T.lastMove = roundMove(d.action);
    if (moves) { T.cell = stepCell(env, T.cell, intended); moved = true; }
  }
  d.unit = env.kind === 'arm' ? 'rad / step' : 'cells / step';
  T.last = d; T.stopped = d.flagged && !moved;
  T.nSteps += 1; if (d.flagged) T.nFlags += 1; if (!s.err) T.nCovered += 1;
  const push = (a, v) => { a.push(v); if (a.length > HISTORY) a.shift(); };
  push(T.hist.u, d.uncertainty); push(T.hist.alpha, s.alpha); push(T.hist.lambda, s.lambda); push(T.hist.flags, d.flagged);
  $('t-step').textContent = String(s.steps);
  // PID tracks the quantile itself: it has no alpha_t (sent as null).
  $('m-u').textContent = fmt(d.uncertainty); $('m-alpha').textContent = s.alpha === null ? 'none' : fmt(s.alpha); $('m-lambda').textContent = fmt(s.lambda);
  $('m-flags').textContent = `${T.nFlags} / ${T.nSteps}`; $('m-cov').textContent = (100 * T.nCovered / T.nSteps).toFixed(0) + '%';
  showFeedback({ source, t: d.t, answer: query ? query.answer : null });
  if (query) await refreshQueries(); else showQueries(s.steps);
  if (env.kind === 'arm' && Math.max(...T.joints.map((q, j) => Math.abs(q - T.env.home[j]))) > 3) msg($('t-msg'), 'The arm is far from home: Reset robot to start.', true);
  const beta = fmt(T.session.settings.beta, 3);
  if (T.showMe) setStatus('flagged', 'SHOW ME: steer where you meant; the arm follows your stick · Done (Enter) hands back');
  else if (d.flagged && !moved) setStatus('flagged', `STOP: U_t ${fmt(d.uncertainty)} > beta ${beta}: ask for help`);
  else if (d.flagged && byIntent) setStatus('flagged', `UNSURE: U_t ${fmt(d.uncertainty)} > beta ${beta} · going where you said`);
  else if (d.flagged && (accepted || T.holding === 'accept')) setStatus('flagged', `UNSURE: U_t ${fmt(d.uncertainty)} > beta ${beta} · going on as it decided`);
  else if (d.flagged && d.kind !== 'Bounded') setStatus('flagged', `UNSURE: the calibrator cannot bound the action (${d.kind.toLowerCase()} interval)`);
  else if (d.flagged) setStatus('flagged', `UNSURE: U_t ${fmt(d.uncertainty)} > beta ${beta}`);
  else setStatus('ok', `Moving · U_t ${fmt(d.uncertainty)} ≤ beta ${beta}`);
  if (moved || env.kind === 'grid') await refreshArm(); else drawTeleop();
}

// ---------- ask for help ----------
// The question in the task's terms: which goal, which grasp, which way; or "show me".
function queryChoices(env) {
  if (env.kind === 'grid') {
    return [['move:up', '↑ up', [0, 1]], ['move:down', '↓ down', [0, -1]], ['move:left', '← left', [-1, 0]], ['move:right', '→ right', [1, 0]]]
      .map(([answer, label, move]) => ({ answer, label, move }));
  }
  const out = [];
  T.targets.forEach((t, i) => { if (t.target) out.push({ answer: t.answer, label: t.short, intent: i }); });
  out.push({ answer: 'show-me', label: 'Show me', showMe: true });
  return out;
}

function openQuery(d, input, shownAt) {
  const env = T.env;
  T.query = { d, input, shownAt: shownAt ?? performance.now() };
  T.stopped = true;
  const why = d.kind !== 'Bounded' ? 'it cannot bound the action yet' : `U_t ${fmt(d.uncertainty)} > beta ${fmt(T.session.settings.beta, 3)}`;
  setStatus('flagged', `STOP: the robot is not sure what you mean (${why}): ask for help`);
  $('t-ask-q').textContent = env.kind === 'grid' ? 'Which way did you mean?' : env.id === 'arm-cup' ? 'Which part of the mug are you reaching for?' : 'Which goal are you heading for?';
  $('t-ask-why').textContent = `The arm stopped: ${why}. Your answer is fed back to the calibrator for this step and the next ones.`;
  const box = $('t-ask-choices'); box.innerHTML = '';
  const choices = queryChoices(env).concat([{ answer: 'accept', label: 'Go on as it decided' }]);
  choices.forEach((c, k) => {
    const b = document.createElement('button');
    b.className = c.answer === 'accept' ? 'ghost' : 'primary'; b.dataset.answer = c.answer;
    b.innerHTML = `<kbd>${k + 1}</kbd> ${c.label}`;
    b.addEventListener('click', () => answerQuery(c));
    box.appendChild(b);
  });
  T.query.choices = choices;
  $('t-ask').classList.remove('hidden');
  $('t-ask').dataset.open = '1';
  T.last = d; drawTeleop();
}

function closeQuery() {
  T.query = null;
  $('t-ask').classList.add('hidden');
  $('t-ask').dataset.open = '0';
}

async function answerQuery(c) {
  const q = T.query;
  if (!q || T.busy) return;
  T.busy = true;
  const env = T.env;
  try {
    const query = { answer: c.answer, seconds: (performance.now() - q.shownAt) / 1000 };
    closeQuery();
    if (c.showMe) {
      // The flagged step itself waits for the first steer; see tShowMe.
      T.showMe = { query, d: q.d, input: q.input, shownAt: q.shownAt, pendingFirst: true };
      setStatus('flagged', 'SHOW ME: steer where you meant; the arm follows your stick · Done (Enter) hands back');
      $('t-done').classList.remove('hidden');
      return;
    }
    let intended;
    if (env.kind === 'grid') intended = c.move ? c.move.slice() : roundMove(q.d.action);
    else if (c.intent !== undefined) intended = await intentTowards(T.targets[c.intent].target, q.input);
    else intended = q.d.action.slice();
    // The answer stands once it is fed back: the goal for the next steps' feedback, and
    // (arm) for the rest of this run of flagged steps. A GridWorld answer is one move.
    const follows = c.intent !== undefined || env.kind === 'grid';
    T.holding = env.kind === 'arm' ? (c.intent !== undefined ? 'goal' : 'accept') : null;
    try {
      await tFinish(q.d, q.input, intended, 'query', true, query, follows);
    } finally {
      if (T.fedBack !== q.d) T.holding = null; // not taken: nothing stands
    }
    if (env.kind === 'arm' && c.intent !== undefined) { $('t-intent').value = String(c.intent); T.intentSource = 'query'; }
  } catch (e) {
    msg($('t-msg'), e.message, true);
    // Refused or lost: the decision is still pending, so ask again.
    if (T.session && !T.query && T.fedBack !== q.d) openQuery(q.d, q.input, q.shownAt);
  } finally { T.busy = false; }
}

// A show-me step: the first one answers the flagged decision still pending.
async function tShowMe(input) {
  if (T.busy || !T.showMe) return;
  const sm = T.showMe;
  if (!sm.pendingFirst) return tStep(input);
  T.busy = true;
  try {
    sm.pendingFirst = false;
    // seconds: from the question to pressing "Show me" (the answer), as set there.
    const intended = await intentTowards(shownTarget(input), input);
    await tFinish(sm.d, input, intended, 'query', true, sm.query, true);
  } catch (e) { msg($('t-msg'), e.message, true); } finally { T.busy = false; }
}

function doneShowing() {
  if (!T.showMe) return;
  const waiting = T.showMe.pendingFirst ? T.showMe : null;
  T.showMe = null; $('t-done').classList.add('hidden');
  if (waiting) { openQuery(waiting.d, waiting.input, waiting.shownAt); return; } // nothing shown: ask again, the clock still running
  setStatus('ok', 'Back to the controller');
}

async function refreshQueries() {
  if (!T.session) return;
  try {
    const q = await api('GET', `/v1/sessions/${T.session.session}/queries`);
    T.queries = q;
    showQueries(q.steps);
  } catch (e) { msg($('t-msg'), e.message, true); }
}

// The session's queries: count, per step of the whole session, seconds per query.
function showQueries(steps) {
  const q = T.queries;
  if (!q) return;
  $('m-queries').textContent = steps > 0 ? `${q.count} (${(100 * q.count / steps).toFixed(0)}%)` : `${q.count}`;
  $('m-spq').textContent = q.seconds_per_query === null ? '–' : q.seconds_per_query.toFixed(1) + ' s';
  $('m-queries').parentElement.dataset.count = String(q.count);
}

function showFeedback(f) {
  const el = $('t-fb');
  if (!f) { el.textContent = 'Feedback: –'; el.dataset.source = ''; return; }
  const what = { decided: "the robot's own action (accepted)", person: 'your goal, as you set it', query: f.answer ? `your answer "${f.answer}"` : 'your answer, still in force' }[f.source] || f.source;
  el.textContent = `Feedback at t = ${f.t}: ${what}`;
  el.dataset.source = f.source;
  el.dataset.t = String(f.t);
}

function roundMove(a) {
  let x = Math.max(-1, Math.min(1, Math.round(a[0]))), y = Math.max(-1, Math.min(1, Math.round(a[1])));
  if (x && y) { if (Math.abs(a[0]) >= Math.abs(a[1])) y = 0; else x = 0; }
  return [x, y];
}
function stepCell(env, c, mv) {
  const n = [c[0] + mv[0], c[1] + mv[1]];
  const free = n[0] >= 0 && n[1] >= 0 && n[0] < env.size && n[1] < env.size && env.rows[n[1]][n[0]] === '.';
  return free ? n : c.slice();
}

function onKeyPress(k) {
  if (currentMode === 'label' && k === 'r') { lReplay(); return; }
  if (currentMode !== 'teleop' || !T.session) return;
  const env = T.env;
  if (T.query) { // digits pick an answer; in GridWorld an arrow key answers too
    const c = T.query.choices;
    const dir = { ArrowUp: 'move:up', w: 'move:up', ArrowDown: 'move:down', s: 'move:down', ArrowLeft: 'move:left', a: 'move:left', ArrowRight: 'move:right', d: 'move:right' }[k];
    const pick = /^[1-9]$/.test(k) ? c[Number(k) - 1] : env.kind === 'grid' && dir ? c.find((x) => x.answer === dir) : null;
    if (pick) answerQuery(pick);
    return;
  }
  if (k === 'Enter' && T.showMe) { doneShowing(); return; }
  if (env.kind === 'grid') {
    const scale = Number($('t-scale').value) || 1;
    const dirs = { ArrowUp: [0, 1], w: [0, 1], ArrowDown: [0, -1], s: [0, -1], ArrowLeft: [-1, 0], a: [-1, 0], ArrowRight: [1, 0], d: [1, 0] };
    // Key steps queue up rather than being dropped while a step is in flight.
    const step = k === ' ' ? [null] : dirs[k] ? [dirs[k]] : null;
    if (step) T.keyQueue = (T.keyQueue || Promise.resolve()).then(async () => {
      while (T.busy) await new Promise((r) => setTimeout(r, 10));
      await tStep([scale], step[0] || undefined);
    });
  }
}

setInterval(() => {
  if (currentMode !== 'teleop') return;
  const v = tInput();
  if (!T.session || T.env.kind !== 'arm' || T.query) return;
  if (v[0] === 0 && v[1] === 0) return;
  const scale = Number($('t-scale').value) || 0.03;
  const u = [v[0] * scale, v[1] * scale];
  if (T.showMe) tShowMe(u); else tStep(u);
}, 1000 / RATE_HZ);

// ---------- label ----------
const Lb = { data: null, trajs: [], traj: null, queue: [], qi: 0, shownAt: 0, labels: [], env: null, eePath: null, play: null, ready: false, gen: 0 };
const lJoy = joystick($('l-joy'), { onClick: (x, y) => lLabel(x, y) });

async function lLoad() {
  const path = $('l-path').value.trim() || $('l-data').value;
  Lb.gen += 1; Lb.play = null; lSetReady(false); // the shown query is gone
  if (!path) { msg($('l-msg'), 'Choose a transitions CSV (e.g. one from `cteleop generate`).', true); return; }
  try {
    msg($('l-msg'), 'Loading…');
    const d = await api('GET', '/v1/ui/trajectory?path=' + encodeURIComponent(path) + (TOKEN ? '&token=' + TOKEN : ''));
    Lb.data = d;
    Lb.env = d.state_dim === 2 ? envById(/prec/i.test(path) ? 'grid-precision' : 'grid-latent') : envById(/cup/i.test(path) ? 'arm-cup' : 'arm-goal');
    const trajs = [];
    d.rows.forEach((r, i) => {
      const key = r.ids.join('/');
      const last = trajs[trajs.length - 1];
      if (last && last.key === key) last.end = i + 1; else trajs.push({ key, start: i, end: i + 1 });
    });
    Lb.trajs = trajs;
    fillSelect($('l-traj'), trajs, (t) => `${t.key || 'all'} (${t.end - t.start} steps)`, (t) => String(trajs.indexOf(t)));
    let m = 0; for (const r of d.rows) for (const u of r.input.slice(0, 2)) m = Math.max(m, Math.abs(u));
    $('l-scale').value = String(m > 0 ? Number(m.toPrecision(2)) : 1);
    msg($('l-msg'), `${d.rows.length} rows, ${trajs.length} trajectories, state ${d.state_dim}, input ${d.input_dim}, action ${d.action_dim}.`);
    await lPickTraj();
  } catch (e) { msg($('l-msg'), e.message, true); }
}

async function lPickTraj() {
  const t = Lb.trajs[Number($('l-traj').value) || 0];
  if (!t) return;
  Lb.gen += 1; Lb.play = null; lSetReady(false);
  Lb.traj = t;
  const every = Math.max(1, Number($('l-every').value) || 10);
  Lb.qi = 0;
  $('l-views').className = 'views ' + Lb.env.kind;
  if (Lb.env.kind === 'arm') {
    const rows = Lb.data.rows.slice(t.start, t.end);
    const r = await api('POST', '/v1/ui/fk', { joints: rows[0].state.slice(0, 7), path: rows.map((x) => x.state.slice(0, 7)) });
    Lb.eePath = r.path_ee;
  }
  // Queries every N steps; with "skip still" only where the end effector
  // moves at least 1 mm over the next N steps (recordings start at rest).
  const skip = $('l-still').checked && Lb.env.kind === 'arm';
  const moves = (i) => {
    const a = Lb.eePath[i - t.start], b = Lb.eePath[Math.min(t.end - 1, i + every) - t.start];
    return Math.hypot(b[0] - a[0], b[1] - a[1], b[2] - a[2]) >= 1e-3;
  };
  Lb.queue = []; for (let i = t.start; i < t.end; i += every) if (!skip || moves(i)) Lb.queue.push(i);
  await lShow();
}

// The longest motion a query plays (the server's cap on a path with links is higher).
const MAX_EVERY = 500;

async function lShow() {
  const st = $('l-status');
  const gen = ++Lb.gen; // a later lShow (Skip, Undo, a new trajectory) wins
  Lb.play = null; lSetReady(false);
  if (!Lb.traj || Lb.qi >= Lb.queue.length) {
    st.className = 'status ok'; st.textContent = Lb.traj ? 'Trajectory done: save, or pick another' : 'Load a recording';
    $('l-q').textContent = Lb.queue.length ? `${Lb.queue.length} / ${Lb.queue.length}` : '–';
    return;
  }
  const i = Lb.queue[Lb.qi], row = Lb.data.rows[i], t = Lb.traj;
  const every = Math.min(MAX_EVERY, Math.max(1, Number($('l-every').value) || 10));
  const last = Math.min(t.end - 1, i + every);
  $('l-q').textContent = `${Lb.qi + 1} / ${Lb.queue.length}`;
  const k = i - t.start;
  // The motion to label: the recorded states from this step to N steps on.
  const play = { k, row, frames: [], plays: 0, token: 0, frame: 0 };
  if (Lb.env.kind === 'arm') {
    const states = Lb.data.rows.slice(i, last + 1).map((x) => x.state.slice(0, 7));
    try {
      const r = await api('POST', '/v1/ui/fk', { joints: states[0], path: states, links: true });
      play.frames = r.path_links;
    } catch (e) { if (gen === Lb.gen) { msg($('l-msg'), e.message, true); st.textContent = 'Could not play this motion'; } return; }
    if (gen !== Lb.gen) return;
  } else {
    play.cells = Lb.data.rows.slice(t.start, t.end).map((x) => [x.state[0], x.state[1]]);
    play.frames = play.cells.slice(k, last - t.start + 1);
  }
  Lb.play = play;
  lJoy.marker = null; lJoy.draw();
  Lb.shownAt = performance.now(); // the query's time runs from here, watching included
  await lPlay();
}

// Draws frame `f` of the motion being labelled.
function lDrawFrame(f) {
  const p = Lb.play;
  if (!p) return;
  f = Math.max(0, Math.min(p.frames.length - 1, f ?? p.frame)); // no frame given: redraw the one shown
  p.frame = f;
  const every = p.frames.length - 1;
  if (Lb.env.kind === 'arm') {
    drawArm('l', Lb.env, { links: p.frames[f], trail: Lb.eePath.slice(0, p.k + f + 1), ahead: Lb.eePath.slice(p.k + f, p.k + every + 1) });
  } else {
    drawGrid($('l-grid'), Lb.env, { cell: p.frames[f], trail: p.cells.slice(0, p.k + f), ahead: p.cells.slice(p.k + f, p.k + every + 1), move: p.row.action.slice(0, 2) });
  }
  $('l-views').dataset.frame = String(f);
}

// Plays the motion (10 frames a second, at least 1.5 s in all), then asks for the input.
async function lPlay() {
  const p = Lb.play;
  if (!p) return;
  const token = ++p.token, st = $('l-status');
  const n = p.frames.length, dt = Math.max(100, 1500 / Math.max(1, n - 1));
  st.className = 'status idle'; st.textContent = `Watch the robot's motion… (t = ${p.row.t})`;
  $('l-views').dataset.playing = '1';
  for (let f = 0; f < n; f++) {
    if (Lb.play !== p || p.token !== token) return; // a replay or the next query took over
    lDrawFrame(f);
    if (f < n - 1) await new Promise((r) => setTimeout(r, dt));
  }
  p.plays += 1;
  lDrawFrame(0); // back to where the motion starts, the path ahead dashed
  $('l-views').dataset.played = String(n);
  $('l-views').dataset.playing = '0';
  $('l-views').dataset.plays = String(p.plays);
  lSetReady(true);
  st.textContent = `Where would you hold the joystick for this motion? (t = ${p.row.t}; R replays it)`;
}

function lReplay() { if (Lb.play) lPlay(); }

// Whether the shown query takes a click (after its motion has played once).
function lSetReady(ready) { Lb.ready = ready; $('l-views').dataset.ready = ready ? '1' : '0'; }

function lLabel(x, y) {
  if (!Lb.traj || Lb.qi >= Lb.queue.length) return;
  if (!Lb.ready) { $('l-status').textContent = 'Watch the motion to the end first, then click.'; lJoy.marker = null; lJoy.draw(); return; }
  const row = Lb.data.rows[Lb.queue[Lb.qi]];
  const seconds = (performance.now() - Lb.shownAt) / 1000;
  const scale = Number($('l-scale').value) || 1;
  const ids = Object.fromEntries(Lb.data.id_columns.map((c, k) => [c, row.ids[k]]));
  // joystick up = +u0 (forward x), left = +u1 (y)
  // A recording without a group or trajectory column is one of each (the server refuses an
  // empty id: the labels CSV would not read back).
  Lb.labels.push({ group: ids.group ?? ids.episode ?? ids.session ?? '0', traj: ids.traj ?? '0', t: row.t, state: row.state,
    input: [y * scale, -x * scale], action: row.action, next_state: row.next_state, seconds });
  Lb.qi += 1; lTable(); lShow();
}

function lTable() {
  const tb = $('l-table').querySelector('tbody'); tb.innerHTML = '';
  for (const l of Lb.labels.slice(-200).reverse()) {
    const tr = document.createElement('tr');
    for (const v of [l.traj || l.group, l.t, l.input[0].toFixed(4), l.input[1].toFixed(4), l.seconds.toFixed(1)]) { const td = document.createElement('td'); td.textContent = v; tr.appendChild(td); }
    tb.appendChild(tr);
  }
  const n = Lb.labels.length, s = Lb.labels.reduce((a, l) => a + l.seconds, 0);
  $('l-n').textContent = String(n); $('l-spq').textContent = n ? (s / n).toFixed(1) : '–';
  $('l-last').textContent = n ? Lb.labels[n - 1].seconds.toFixed(1) + ' s' : '–';
}

function costTable(rows) {
  const tb = $('l-cost').querySelector('tbody'); tb.innerHTML = '';
  for (const r of rows) {
    const tr = document.createElement('tr');
    for (const v of [r.person, r.queries, r.seconds.toFixed(1), r.seconds_per_query.toFixed(2)]) { const td = document.createElement('td'); td.textContent = v; tr.appendChild(td); }
    tb.appendChild(tr);
  }
}

async function lSave() {
  if (!Lb.labels.length) { msg($('l-result'), 'Nothing labelled yet.', true); return; }
  try {
    const r = await api('POST', '/v1/ui/labels', { person: $('l-person').value.trim(), source: Lb.data ? Lb.data.path : '', labels: Lb.labels });
    msg($('l-result'), `Saved ${r.queries} labels (${r.seconds_per_query.toFixed(1)} s/query) to ${r.csv}`);
    $('l-result').dataset.csv = r.csv;
    costTable(r.table); Lb.labels = []; lTable();
  } catch (e) { msg($('l-result'), e.message, true); }
}

// ---------- modes and start-up ----------
function setMode(m) {
  currentMode = m;
  for (const b of document.querySelectorAll('.tab')) b.classList.toggle('active', b.dataset.mode === m);
  $('mode-teleop').classList.toggle('hidden', m !== 'teleop');
  $('mode-label').classList.toggle('hidden', m !== 'label');
  keys.clear();
  requestAnimationFrame(() => { drawTeleop(); tJoy.draw(); lJoy.draw(); if (Lb.play) lDrawFrame(); });
}
for (const b of document.querySelectorAll('.tab')) b.addEventListener('click', () => setMode(b.dataset.mode));

async function init() {
  try {
    const h = await api('GET', '/v1/health');
    $('conn').textContent = `server ${h.version} · ${h.durability}`;
    catalog = await api('GET', '/v1/ui/catalog');
  } catch (e) { $('conn').textContent = 'server unreachable: ' + e.message; return; }
  fillSelect($('t-env'), catalog.envs, (e) => e.label, (e) => e.id);
  const qp = new URLSearchParams(location.search); // ?env=ID&mode=label
  $('t-env').value = envById(qp.get('env')) ? qp.get('env') : 'arm-goal';
  fillSelect($('t-method'), catalog.methods, (m) => m, (m) => m);
  $('t-method').value = catalog.live_default;
  $('t-method').addEventListener('change', methodNote);
  methodNote();
  fillSelect($('l-data'), catalog.data.length ? catalog.data : [{ name: '(none found: type a path below)', path: '' }], (d) => d.name, (d) => d.path);
  updateModelList();
  $('t-env').addEventListener('change', () => { updateModelList(); T.session = null; delete document.body.dataset.sessionEnv; msg($('t-msg'), ''); T.env = envById($('t-env').value); setStatus('idle', 'Start a session'); tResetRobot(); });
  $('t-start').addEventListener('click', tStart);
  $('t-intent').addEventListener('change', () => { T.intentSource = Number($('t-intent').value) > 0 ? 'person' : 'decided'; });
  $('t-done').addEventListener('click', doneShowing);
  $('l-replay').addEventListener('click', lReplay);
  $('t-reset').addEventListener('click', tResetRobot);
  $('l-load').addEventListener('click', lLoad);
  $('l-traj').addEventListener('change', lPickTraj);
  $('l-every').addEventListener('change', lPickTraj);
  $('l-still').addEventListener('change', lPickTraj);
  $('l-skip').addEventListener('click', () => { Lb.qi += 1; lShow(); });
  $('l-undo').addEventListener('click', () => { if (Lb.labels.length && Lb.qi > 0) { Lb.labels.pop(); Lb.qi -= 1; lTable(); lShow(); } });
  $('l-save').addEventListener('click', lSave);
  api('GET', '/v1/ui/labels/cost').then((r) => costTable(r.table)).catch(() => {});
  tResetRobot();
  if (qp.get('mode') === 'label') setMode('label');
  document.body.dataset.ready = '1';
}
window.addEventListener('resize', () => { drawTeleop(); tJoy.draw(); lJoy.draw(); if (Lb.play && currentMode === 'label') lDrawFrame(); });
window.addEventListener('view3d-ready', () => { drawTeleop(); if (Lb.play) lDrawFrame(); });
init();
