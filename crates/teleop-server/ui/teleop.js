// conformal-teleop web UI: the teleoperate mode and its questions. Classic scripts loaded in order by
// index.html (common.js, teleop.js, label.js, app.js), sharing one global scope.
'use strict';

// ---------- teleoperate ----------
const T = { session: null, env: null, joints: null, cell: null, links: null, ee: null, trail: [], busy: false,
  hist: { u: [], alpha: [], lambda: [], flags: [] }, last: null, stopped: false, nFlags: 0, nCovered: 0, nSteps: 0,
  // Ask for help: the open question (a flagged decision awaiting the person's answer), the answer
  // still in force for the run of flagged steps it was given in, "show me" steering, and where
  // the standing intended action comes from (decided / person / query).
  // holding: null, or the answer ('accept' or a goal) in force for the current run of flagged steps.
  query: null, holding: null, showMe: null, intentSource: 'decided', queries: null,
  // The session's query policy ('always', or one that asks at some steps only), the labels
  // it has asked (the step reply's `asked`, null until the first step of this page) and the
  // steps acknowledged; and how many of this page's steps were labelled.
  policy: 'always', asked: null, stepsDone: 0, nLabelled: 0 };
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
    const open = { user: $('t-user').value.trim() || 'guest', model,
      method: $('t-method').value, alpha: Number($('t-alpha').value), beta: Number($('t-beta').value) };
    const policy = queryPolicy();
    if (policy !== 'always') open.query = policy; // always: the request as before the policies
    const s = await api('POST', '/v1/sessions', open);
    const want = env.kind === 'arm' ? 7 : 2;
    if (s.state_dim !== want) throw new Error(`controller expects a ${s.state_dim}-dim state, ${env.label} has ${want}`);
    // Everything of the old session goes before the first await, so that no
    // step of the new one starts from the old robot.
    closeQuery(); T.showMe = null; $('t-done').classList.add('hidden'); T.holding = null;
    T.session = s; T.env = env; T.hist = { u: [], alpha: [], lambda: [], flags: [] }; T.last = null;
    T.nFlags = 0; T.nCovered = 0; T.nSteps = 0; T.nLabelled = 0; T.queries = null;
    T.policy = s.settings.query || 'always'; T.asked = s.steps === 0 ? 0 : null; T.stepsDone = s.steps;
    T.intentSource = Number($('t-intent').value) > 0 ? 'person' : 'decided';
    tResetRobot();
    showFeedback(null);
    $('m-beta').textContent = fmt(s.settings.beta, 3); $('m-method').textContent = s.method;
    for (const m of ['m-u', 'm-alpha', 'm-lambda', 'm-flags', 'm-cov', 'm-queries', 'm-spq']) $(m).textContent = '–';
    $('t-step').textContent = String(s.steps);
    showLabels();
    const asks = T.policy === 'always' ? '' : `, asking ${T.policy}`;
    msg($('t-msg'), `Session ${s.session} (${s.method}${asks}, ${s.steps} earlier steps). Drive with the arrow keys.`);
    setStatus('ok', 'Ready: push the joystick');
    document.body.dataset.sessionEnv = env.id;
    document.activeElement && document.activeElement.blur();
    await refreshQueries();
    document.body.dataset.sessionStarted = String(Number(document.body.dataset.sessionStarted || 0) + 1);
  } catch (e) {
    // One session per user and controller keeps its method: say what to do.
    const conflict = /^settings_conflict/.test(e.message);
    msg($('t-msg'), conflict ? `${e.message}. This user's calibration with this controller is kept with the method and query policy it began with: pick those, or type a new user name for a fresh session.` : e.message, true);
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

// When the robot asks for the intended action (the session's query policy, fixed once it
// is opened): the five forms, their parameters' defaults, and what each does.
const QUERY_FORMS = {
  always: { arg: null, note: 'every step is fed back (the paper\'s setting); the question appears only on a flagged step.' },
  random: { arg: '0.3', hint: 'P', note: 'each step is asked with probability P.' },
  flagged: { arg: null, note: 'only flagged steps (U_t > beta) are asked: outside the coverage guarantee, which needs every step to have a chance.' },
  uncertainty: { arg: '0.1,1', hint: 'PMIN,PMAX', note: 'p_t rises from PMIN at U_t = 0 to PMAX from U_t = beta on.' },
  budget: { arg: '25,100', hint: 'LABELS,STEPS', note: 'about LABELS labels every STEPS steps, asked where U_t is large.' },
};

// The policy as the open request writes it: `always`, `random:0.3`, `budget:25,100`, ...
function queryPolicy() {
  const kind = $('t-query').value, form = QUERY_FORMS[kind];
  return form && form.arg !== null ? `${kind}:${$('t-query-arg').value.replace(/\s+/g, '')}` : kind;
}

// The parameter field follows the chosen form (its default filled in); the note says what it does.
function queryNote(changed) {
  const kind = $('t-query').value, form = QUERY_FORMS[kind] || QUERY_FORMS.always, arg = $('t-query-arg');
  arg.disabled = form.arg === null;
  if (changed) arg.value = form.arg === null ? '' : form.arg;
  arg.placeholder = form.hint || 'no parameter';
  const rest = kind === 'always' ? '' : ' The question appears at each asked step, flagged or not; your answer is its label. The other steps go unlabelled. Not with the published loops.';
  $('t-query-note').textContent = `${form.hint ? kind + ':' + form.hint : kind}: ${form.note}${rest}`;
}

// "labels used / steps": the labels the policy has asked, of the steps acknowledged.
function showLabels() {
  const on = T.session && T.policy !== 'always', kv = $('t-labels-kv'), el = $('t-labels');
  kv.classList.toggle('hidden', !on);
  if (!on) return;
  const asked = T.asked === null ? '–' : String(T.asked);
  el.textContent = `${asked} / ${T.stepsDone}`;
  kv.dataset.asked = T.asked === null ? '' : String(T.asked);
  kv.dataset.steps = String(T.stepsDone);
}
function labelsText() { return `labels ${T.asked === null ? '–' : T.asked} / ${T.stepsDone} steps`; }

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
    // A policy other than always asks at the steps it picks, flagged or not. A standing
    // answer labels the rest of its flagged run; a GridWorld arrow key is its own answer.
    if (T.policy !== 'always' && d.ask && !T.holding && !intendedOverride) {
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
  // A step the policy did not ask ends with no label (`action: null`); the robot still
  // moves by what was decided or answered. (With `always` every step is asked.)
  const labelled = d.ask !== false;
  const body = labelled ? { action: intended, t: d.t, source } : { action: null, t: d.t };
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
  const got = s.labelled !== false;
  T.nSteps += 1; if (d.flagged) T.nFlags += 1;
  if (got) { T.nLabelled += 1; if (!s.err) T.nCovered += 1; }
  const push = (a, v) => { a.push(v); if (a.length > HISTORY) a.shift(); };
  // An unlabelled step has no alpha_t or lambda_t of its own: no sample (undefined), which
  // the plot bridges, unlike null (unbounded, or PID's alpha), which it leaves as a gap.
  push(T.hist.u, d.uncertainty); push(T.hist.alpha, got ? s.alpha : undefined); push(T.hist.lambda, got ? s.lambda : undefined); push(T.hist.flags, d.flagged);
  $('t-step').textContent = String(s.steps);
  T.stepsDone = s.steps; if (typeof s.asked === 'number') T.asked = s.asked;
  showLabels();
  // PID tracks the quantile itself: it has no alpha_t (sent as null).
  $('m-u').textContent = fmt(d.uncertainty);
  if (got) { $('m-alpha').textContent = s.alpha === null ? 'none' : fmt(s.alpha); $('m-lambda').textContent = fmt(s.lambda); }
  $('m-flags').textContent = `${T.nFlags} / ${T.nSteps}`; $('m-cov').textContent = T.nLabelled ? (100 * T.nCovered / T.nLabelled).toFixed(0) + '%' : '–';
  showFeedback({ source, t: d.t, answer: query ? query.answer : null, labelled: got });
  if (query) await refreshQueries(); else showQueries(s.steps);
  if (env.kind === 'arm' && Math.max(...T.joints.map((q, j) => Math.abs(q - T.env.home[j]))) > 3) msg($('t-msg'), 'The arm is far from home: Reset robot to start.', true);
  const beta = fmt(T.session.settings.beta, 3);
  if (T.showMe) setStatus('flagged', 'SHOW ME: steer where you meant; the arm follows your stick · Done (Enter) hands back');
  else if (d.flagged && !moved) setStatus('flagged', `STOP: U_t ${fmt(d.uncertainty)} > beta ${beta}: ask for help`);
  else if (d.flagged && byIntent) setStatus('flagged', `UNSURE: U_t ${fmt(d.uncertainty)} > beta ${beta} · going where you said`);
  else if (d.flagged && (accepted || T.holding === 'accept')) setStatus('flagged', `UNSURE: U_t ${fmt(d.uncertainty)} > beta ${beta} · going on as it decided`);
  else if (d.flagged && d.kind !== 'Bounded') setStatus('flagged', `UNSURE: the calibrator cannot bound the action (${d.kind.toLowerCase()} interval)`);
  else if (d.flagged) setStatus('flagged', `UNSURE: U_t ${fmt(d.uncertainty)} > beta ${beta}`);
  else setStatus('ok', `Moving · U_t ${fmt(d.uncertainty)} ≤ beta ${beta}${got ? '' : ' · not asked'}`);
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

// The question: at a flagged step (stop on), or at a step the query policy asks.
function openQuery(d, input, shownAt) {
  const env = T.env, policy = T.policy !== 'always';
  T.query = { d, input, shownAt: shownAt ?? performance.now() };
  T.stopped = !!d.flagged;
  $('t-ask-q').textContent = env.kind === 'grid' ? 'Which way did you mean?' : env.id === 'arm-cup' ? 'Which part of the mug are you reaching for?' : 'Which goal are you heading for?';
  const p = `p_t ${fmt(d.label_prob, 2)}`;
  if (d.flagged) {
    const why = d.kind !== 'Bounded' ? 'it cannot bound the action yet' : `U_t ${fmt(d.uncertainty)} > beta ${fmt(T.session.settings.beta, 3)}`;
    setStatus('flagged', `STOP: the robot is not sure what you mean (${why}): ask for help`);
    const fed = !policy ? 'Your answer is fed back to the calibrator for this step and the next ones.'
      : d.ask ? `The query policy (${T.policy}) asks this step too (${p}): your answer is its label, and stands for the rest of this run of flagged steps.`
        : `The query policy (${T.policy}) did not ask this step (${p}): your answer steers the arm, but this step ends with no label.`;
    $('t-ask-why').textContent = `The arm stopped: ${why}. ${fed}`;
  } else {
    setStatus('asking', `ASK: the robot asks what you mean (${p})`);
    $('t-ask-why').textContent = `The query policy (${T.policy}) asks for this step's label (${p}; U_t ${fmt(d.uncertainty)} ≤ beta ${fmt(T.session.settings.beta, 3)}). The arm waits for your answer, which is fed back to the calibrator for this step.`;
  }
  $('t-ask').classList.toggle('policy', !d.flagged);
  $('t-ask').dataset.kind = d.flagged ? 'flagged' : 'policy';
  $('t-ask-labels').classList.toggle('hidden', !policy);
  $('t-ask-labels').textContent = policy ? `${labelsText()} so far` : '';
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
    // (Only a flagged step's answer holds: an asked unflagged step's is that step's.)
    T.holding = env.kind === 'arm' && q.d.flagged ? (c.intent !== undefined ? 'goal' : 'accept') : null;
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
  if (f.labelled === false) {
    el.textContent = `Feedback at t = ${f.t}: no label (the policy did not ask${f.answer ? `; your answer "${f.answer}" steered the arm` : ''})`;
    el.dataset.source = 'none'; el.dataset.t = String(f.t); return;
  }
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
