// conformal-teleop web UI: modes and start-up. Classic scripts loaded in order by
// index.html (common.js, teleop.js, label.js, app.js), sharing one global scope.
'use strict';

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
  $('t-query').addEventListener('change', () => queryNote(true));
  queryNote(true);
  fillSelect($('l-data'), catalog.data.length ? catalog.data : [{ name: '(none found: type a path below)', path: '' }], (d) => d.name, (d) => d.path);
  updateModelList();
  $('t-env').addEventListener('change', () => { updateModelList(); T.session = null; showLabels(); delete document.body.dataset.sessionEnv; msg($('t-msg'), ''); T.env = envById($('t-env').value); setStatus('idle', 'Start a session'); tResetRobot(); });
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
