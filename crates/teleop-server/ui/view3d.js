// 3-D view of the 7-joint arm scene (three.js, vendored under ./vendor/three/).
//
// An ES module; app.js is a classic script, so the API goes on window.View3D:
//   View3D.create(canvas) -> { webgl, update(scene), resetView() }
//   View3D.ready === true once this module has run; a 'view3d-ready' event is
//   dispatched on window at that moment (modules run after classic scripts).
// scene = { links: [[x,y,z] x 9] | null, trail: [[x,y,z]...], ahead: [[x,y,z]...],
//           flagged: bool, env: { goals?, mug?, grasps? } }
// World frame: metres, z up, robot base at the origin, x forward, y left.
// Rendering is on demand (update, orbit drag/zoom, resize), never a loop.
// canvas.dataset.webgl is '1' or '0'; canvas.dataset.frames counts renders.

import * as THREE from './vendor/three/three.module.min.js';
import { OrbitControls } from './vendor/three/OrbitControls.js';

const COLOR = {
  background: 0xfbfcfd, link: 0x9aa3b2, joint: 0x3b4456, base: 0x5d6678,
  ok: 0x1f8a4c, flagged: 0xc0392b, blue: 0x2f6fdb, red: 0xd2453b,
  mug: 0xa0652e, trail: 0x8d96a6, ahead: 0xe08a00,
  gridMinor: 0xe3e7ee, gridAxis: 0xb4bccb,
};
const HOME = { position: [1.6, -1.2, 1.1], target: [0.35, 0, 0.3] };
const LINK_RADIUS = 0.025;

function create(canvas) {
  // three.js r163+ needs WebGL 2. The context is made here so that its absence
  // is a quiet null (three.js itself would log console errors, then throw).
  let renderer = null;
  try {
    const gl = canvas.getContext('webgl2', { alpha: false, antialias: true, stencil: false });
    if (gl) renderer = new THREE.WebGLRenderer({ canvas, context: gl, antialias: true });
  } catch (e) { renderer = null; }
  if (!renderer) {                             // the page shows a note instead
    canvas.dataset.webgl = '0';
    return { webgl: false, update() {}, resetView() {} };
  }
  canvas.dataset.webgl = '1';
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.shadowMap.enabled = true;           // the arm's shadow shows its height
  renderer.shadowMap.type = THREE.PCFSoftShadowMap;

  const scene = new THREE.Scene();
  scene.background = new THREE.Color(COLOR.background);

  const camera = new THREE.PerspectiveCamera(34, 1, 0.01, 50);
  camera.up.set(0, 0, 1);                      // before OrbitControls: it reads camera.up once
  const controls = new OrbitControls(camera, canvas);
  controls.enableDamping = false;              // damping would need a render loop
  controls.minDistance = 0.3;
  controls.maxDistance = 6;
  function resetView() {
    camera.position.set(...HOME.position);
    controls.target.set(...HOME.target);
    controls.update();
    requestRender();
  }

  // Lights. HemisphereLight takes "up" from its position (default +y): put it on +z.
  const hemi = new THREE.HemisphereLight(0xffffff, 0xc4cad4, 1.6);
  hemi.position.set(0, 0, 1);
  scene.add(hemi);
  const sun = new THREE.DirectionalLight(0xffffff, 1.8);
  sun.position.set(1.2, -0.8, 2.4);
  sun.target.position.set(0.35, 0, 0);
  sun.castShadow = true;
  sun.shadow.mapSize.set(1024, 1024);
  Object.assign(sun.shadow.camera, { left: -1, right: 1, top: 1, bottom: -1, near: 0.5, far: 5 });
  sun.shadow.bias = -0.0005;
  scene.add(sun, sun.target);

  // Floor: 0.1 m grid in z = 0 (the lines through the origin darker) and an
  // invisible plane that only receives shadows.
  scene.add(makeGrid(-0.4, 1.2, -0.8, 0.8, 0.1));
  const floor = new THREE.Mesh(new THREE.PlaneGeometry(1.6, 1.6),
    new THREE.ShadowMaterial({ opacity: 0.12 }));
  floor.position.set(0.4, 0, -0.0005);         // just under the grid lines
  floor.receiveShadow = true;
  scene.add(floor);

  // Shared geometries and materials; meshes are pooled and only moved/hidden.
  const geo = {
    rod: new THREE.CylinderGeometry(LINK_RADIUS, LINK_RADIUS, 1, 20), // unit length along +y
    joint: new THREE.SphereGeometry(0.034, 20, 14),
    ee: new THREE.SphereGeometry(0.04, 24, 16),
    ball: new THREE.SphereGeometry(0.03, 24, 16),
    ring: new THREE.TorusGeometry(0.035, 0.006, 10, 40),   // lies flat in the xy plane
    smallRing: new THREE.TorusGeometry(0.025, 0.005, 10, 32),
    stem: new THREE.CylinderGeometry(0.0025, 0.0025, 1, 6),
    // Mug: unit radius, 0.1 m high, axis turned to +z, bottom at z = 0.
    mug: new THREE.CylinderGeometry(1, 1, 0.1, 40).rotateX(Math.PI / 2).translate(0, 0, 0.05),
    base: new THREE.CylinderGeometry(0.075, 0.085, 0.03, 40).rotateX(Math.PI / 2).translate(0, 0, 0.015),
  };
  const mat = (color, extra) => new THREE.MeshStandardMaterial({ color, roughness: 0.55, metalness: 0.05, ...extra });
  const m = {
    link: mat(COLOR.link), joint: mat(COLOR.joint), base: mat(COLOR.base),
    ee: mat(COLOR.ok), blue: mat(COLOR.blue), red: mat(COLOR.red), mug: mat(COLOR.mug),
  };
  // A faint thin stem joins each goal's object to its target, to show the height.
  const faint = (color) => new THREE.MeshBasicMaterial({ color, transparent: true, opacity: 0.35 });
  const stemMat = { blue: faint(COLOR.blue), red: faint(COLOR.red) };

  const arm = new THREE.Group();
  const env = new THREE.Group();
  scene.add(arm, env);
  const base = shadowed(new THREE.Mesh(geo.base, m.base));
  const ee = shadowed(new THREE.Mesh(geo.ee, m.ee));
  arm.add(base, ee);

  // pool(parent, make): get(i) returns the i-th object (made on first use),
  // end(n) hides every object from n on. Objects are never removed.
  function pool(parent, make) {
    const items = [];
    return {
      get(i) { if (!items[i]) { items[i] = make(); parent.add(items[i]); } items[i].visible = true; return items[i]; },
      end(n) { for (let i = n; i < items.length; i++) items[i].visible = false; },
    };
  }
  const rods = pool(arm, () => shadowed(new THREE.Mesh(geo.rod, m.link)));
  const joints = pool(arm, () => shadowed(new THREE.Mesh(geo.joint, m.joint)));
  const goalBalls = pool(env, () => shadowed(new THREE.Mesh(geo.ball, m.blue)));
  const goalRings = pool(env, () => new THREE.Mesh(geo.ring, m.blue));
  const goalStems = pool(env, () => new THREE.Mesh(geo.stem, stemMat.blue));
  const mugs = pool(env, () => shadowed(new THREE.Mesh(geo.mug, m.mug)));
  const graspRings = pool(env, () => new THREE.Mesh(geo.smallRing, m.mug));

  // Paths are unlit (MeshBasicMaterial) so they read as flat lines of exact colour.
  const trail = new Tube(scene, 0.004, new THREE.MeshBasicMaterial({ color: COLOR.trail }));
  const ahead = new Tube(scene, 0.005, new THREE.MeshBasicMaterial({ color: COLOR.ahead }), 0.025, 0.015); // dash, gap (m)

  const a = new THREE.Vector3(), b = new THREE.Vector3();

  function update(s) {
    s = s || {};
    const links = Array.isArray(s.links) && s.links.length >= 2 ? s.links : null;
    arm.visible = !!links;
    if (links) {
      const n = links.length;
      base.position.set(...links[0]);
      for (let i = 0; i + 1 < n; i++) {
        a.set(...links[i]); b.set(...links[i + 1]);
        const rod = rods.get(i);
        rod.visible = placeRod(rod, a, b);     // hidden if two frames coincide
      }
      rods.end(n - 1);
      for (let i = 1; i + 1 < n; i++) joints.get(i - 1).position.set(...links[i]);
      joints.end(n - 2);
      ee.position.set(...links[n - 1]);
      m.ee.color.setHex(s.flagged ? COLOR.flagged : COLOR.ok);
    }

    const e = s.env || {};
    const goals = e.goals || [];
    goals.forEach((g, i) => {
      const blue = String(g.label || '').includes('blue');
      const ball = goalBalls.get(i), ring = goalRings.get(i);
      ball.material = ring.material = blue ? m.blue : m.red;
      ball.position.set(g.object[0], g.object[1], 0.03);
      ring.position.set(...g.target);
      const stem = goalStems.get(i);
      stem.material = blue ? stemMat.blue : stemMat.red;
      stem.visible = placeRod(stem, a.set(g.object[0], g.object[1], 0.06), b.set(...g.target));
    });
    goalBalls.end(goals.length); goalRings.end(goals.length); goalStems.end(goals.length);
    if (e.mug) {
      const mug = mugs.get(0);
      mug.position.set(e.mug.object[0], e.mug.object[1], 0);
      mug.scale.set(e.mug.radius, e.mug.radius, 1);
    }
    mugs.end(e.mug ? 1 : 0);
    const grasps = e.grasps || [];
    grasps.forEach((g, i) => graspRings.get(i).position.set(...g.target));
    graspRings.end(grasps.length);

    trail.set(s.trail);
    ahead.set(s.ahead);
    requestRender();
  }

  // Rendering: requests are coalesced into one animation frame.
  let pending = false, frames = 0;
  function renderNow() {
    if (!canvas.clientWidth || !canvas.clientHeight) return;   // hidden (display: none)
    renderer.render(scene, camera);
    canvas.dataset.frames = String(++frames);
  }
  function requestRender() {
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => { pending = false; renderNow(); });
  }
  function fitSize() {
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (!w || !h) return false;
    renderer.setPixelRatio(window.devicePixelRatio || 1);
    renderer.setSize(w, h, false);             // false: leave the CSS size to the stylesheet
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    return true;
  }
  // setSize() clears the canvas; ResizeObserver callbacks run after layout and
  // before paint, so rendering right there avoids a blank frame while resizing.
  new ResizeObserver(() => { if (fitSize()) renderNow(); }).observe(canvas);
  controls.addEventListener('change', requestRender);
  canvas.addEventListener('webglcontextrestored', requestRender);

  fitSize();
  resetView();
  return { webgl: true, update, resetView };
}

function shadowed(mesh) { mesh.castShadow = true; return mesh; }

// Put a unit-length, +y-axis rod (geo.rod, a stem, a Tube piece) between a and b
// (Vector3s; b is clobbered). Returns false if they coincide.
const _Y = new THREE.Vector3(0, 1, 0);
function placeRod(obj, a, b) {
  const len = a.distanceTo(b);
  if (len < 1e-6) return false;
  obj.position.addVectors(a, b).multiplyScalar(0.5);
  obj.quaternion.setFromUnitVectors(_Y, b.sub(a).divideScalar(len));
  obj.scale.set(1, len, 1);
  return true;
}

// A 3-D polyline of thin cylinders, solid or dashed. WebGL draws GL lines 1 px
// wide whatever linewidth says, too faint for a path, so each segment (or dash)
// is one instance of an InstancedMesh; updates only rewrite instance matrices.
class Tube {
  constructor(parent, radius, material, dash = 0, gap = 0) {
    Object.assign(this, { parent, material, dash, gap, capacity: 0, mesh: null, ends: [] });
    this.geometry = new THREE.CylinderGeometry(radius, radius, 1, 8);
    this.grow(256);
  }
  grow(capacity) {                             // an InstancedMesh's size is fixed: replace it
    if (this.mesh) { this.parent.remove(this.mesh); this.mesh.dispose(); }
    this.capacity = capacity;
    this.mesh = new THREE.InstancedMesh(this.geometry, this.material, capacity);
    this.mesh.instanceMatrix.setUsage(THREE.DynamicDrawUsage);
    this.mesh.frustumCulled = false;           // its bounding sphere is never recomputed
    this.mesh.count = 0;
    this.parent.add(this.mesh);
  }
  set(points) {
    const e = this.ends;                       // [x0,y0,z0, x1,y1,z1] per piece, reused
    e.length = 0;
    const n = Array.isArray(points) ? points.length : 0;
    const period = this.dash + this.gap;
    let phase = 0;                             // arc length into the current dash + gap
    for (let i = 0; i + 1 < n; i++) {
      const [ax, ay, az] = points[i], [bx, by, bz] = points[i + 1];
      const len = Math.hypot(bx - ax, by - ay, bz - az);
      if (!this.dash) { e.push(ax, ay, az, bx, by, bz); continue; }
      // Dashes continue across vertices, so a dash may be cut in two at a corner.
      for (let t = 0; t < len;) {
        const inDash = phase < this.dash;
        const step = Math.min(len - t, (inDash ? this.dash : period) - phase);
        if (inDash) {
          const u = t / len, v = (t + step) / len;
          e.push(ax + (bx - ax) * u, ay + (by - ay) * u, az + (bz - az) * u,
                 ax + (bx - ax) * v, ay + (by - ay) * v, az + (bz - az) * v);
        }
        t += step;
        phase = (phase + step) % period;
      }
    }
    const pieces = e.length / 6;
    if (pieces > this.capacity) this.grow(Math.max(pieces, 2 * this.capacity));
    const o = Tube.tmp, a = Tube.a, b = Tube.b;
    let k = 0;
    for (let i = 0; i < pieces; i++) {
      a.fromArray(e, 6 * i); b.fromArray(e, 6 * i + 3);
      if (!placeRod(o, a, b)) continue;
      o.updateMatrix();
      this.mesh.setMatrixAt(k++, o.matrix);
    }
    this.mesh.count = k;
    this.mesh.instanceMatrix.needsUpdate = true;
  }
}
Tube.tmp = new THREE.Object3D();
Tube.a = new THREE.Vector3();
Tube.b = new THREE.Vector3();

// Grid lines every `step` over [x0, x1] x [y0, y1] at z = 0; the x and y axes darker.
function makeGrid(x0, x1, y0, y1, step) {
  const minor = [], axis = [];
  const k = (v) => Math.round(v / step);
  for (let i = k(x0); i <= k(x1); i++) (i === 0 ? axis : minor).push(i * step, y0, 0, i * step, y1, 0);
  for (let j = k(y0); j <= k(y1); j++) (j === 0 ? axis : minor).push(x0, j * step, 0, x1, j * step, 0);
  const group = new THREE.Group();
  for (const [v, color] of [[minor, COLOR.gridMinor], [axis, COLOR.gridAxis]]) {
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.Float32BufferAttribute(v, 3));
    group.add(new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color })));
  }
  return group;
}

window.View3D = Object.assign(window.View3D || {}, { create, ready: true });
window.dispatchEvent(new Event('view3d-ready'));
