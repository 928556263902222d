// conformal-teleop web UI: the label mode. Classic scripts loaded in order by
// index.html (common.js, teleop.js, label.js, app.js), sharing one global scope.
'use strict';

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
