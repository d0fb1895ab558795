// kinesics viewer: frame decoding, forward kinematics, the figure (three.js) and the strip
// chart. One source for the live page (app.js imports it) and for the self-contained file of
// `kinesics generate --html` (which inlines this file and calls playRecording). No imports:
// the caller passes the three.js module in, so that both can load it their own way.
// Protocol: docs/protocol.md (version 1).

export const FLAG_DECISION = 1;
export const FLAG_TRANSITION = 2;
export const FLAG_GESTURE = 4;
export const FLAG_TRANSLATIONS = 8;
const HEADER_BYTES = 48;

/** Bytes of one binary frame message. */
export function frameBytes(joints, features, translations = false) {
  return HEADER_BYTES + 16 * joints + (translations ? 12 * joints : 0) + 4 * features;
}

/** One binary frame message (an ArrayBuffer, at byteOffset) -> a plain object. */
export function decodeFrame(buffer, byteOffset = 0) {
  const v = new DataView(buffer, byteOffset);
  if (v.byteLength < HEADER_BYTES || v.getUint8(0) !== 1) {
    throw new Error('not a kinesics frame message');
  }
  const flags = v.getUint8(1);
  const J = v.getUint16(2, true);
  const D = v.getUint16(32, true);
  const hasT = (flags & FLAG_TRANSLATIONS) !== 0;
  if (v.byteLength < frameBytes(J, D, hasT)) throw new Error('truncated frame message');
  const rotations = new Float32Array(4 * J);
  let o = HEADER_BYTES;
  for (let i = 0; i < 4 * J; i++, o += 4) rotations[i] = v.getFloat32(o, true);
  let translations = null;
  if (hasT) {
    translations = new Float32Array(3 * J);
    for (let i = 0; i < 3 * J; i++, o += 4) translations[i] = v.getFloat32(o, true);
  }
  const features = new Float32Array(D);
  for (let i = 0; i < D; i++, o += 4) features[i] = v.getFloat32(o, true);
  return {
    flags, joints: J, index: v.getUint32(4, true), time: v.getFloat64(8, true),
    edge: v.getInt32(16, true), node: v.getInt32(20, true),
    combination: v.getInt32(24, true), gesture: v.getInt32(28, true),
    character: v.getUint16(34, true),
    root: [v.getFloat32(36, true), v.getFloat32(40, true), v.getFloat32(44, true)],
    rotations, translations, features,
    decision: (flags & FLAG_DECISION) !== 0,
    transition: (flags & FLAG_TRANSITION) !== 0,
  };
}

/** "transition" or "continuation": the kind of the edge a frame belongs to. */
export function edgeKind(frame) {
  return frame.transition ? 'transition' : 'continuation';
}

// ------------------------------------------------------------------ quaternions (w, x, y, z)
function qmul(a, ai, b, bi, out, oi) {
  const aw = a[ai], ax = a[ai + 1], ay = a[ai + 2], az = a[ai + 3];
  const bw = b[bi], bx = b[bi + 1], by = b[bi + 2], bz = b[bi + 3];
  out[oi] = aw * bw - ax * bx - ay * by - az * bz;
  out[oi + 1] = aw * bx + ax * bw + ay * bz - az * by;
  out[oi + 2] = aw * by - ax * bz + ay * bw + az * bx;
  out[oi + 3] = aw * bz + ax * by - ay * bx + az * bw;
}

function qrot(q, qi, v, vi, out, oi) {
  // v' = v + w t + q.xyz x t, t = 2 q.xyz x v
  const w = q[qi], x = q[qi + 1], y = q[qi + 2], z = q[qi + 3];
  const vx = v[vi], vy = v[vi + 1], vz = v[vi + 2];
  const tx = 2 * (y * vz - z * vy), ty = 2 * (z * vx - x * vz), tz = 2 * (x * vy - y * vx);
  out[oi] = vx + w * tx + (y * tz - z * ty);
  out[oi + 1] = vy + w * ty + (z * tx - x * tz);
  out[oi + 2] = vz + w * tz + (x * ty - y * tx);
}

/**
 * The skeleton of a protocol header and its forward kinematics:
 * R_j = R_parent(j) q_j, p_j = p_parent(j) + R_parent(j) t_j, with t_0 the root position and
 * t_j = offsets[j] (or the frame's joint translations when it carries them).
 */
export class Skeleton {
  constructor(sk) {
    this.names = sk.names.slice();
    this.parents = Int32Array.from(sk.parents);
    const J = this.names.length;
    this.J = J;
    this.offsets = new Float64Array(3 * J);
    sk.offsets.forEach((o, j) => this.offsets.set(o, 3 * j));
    const es = sk.end_sites || {parents: [], offsets: []};
    this.endParents = Int32Array.from(es.parents);
    this.endOffsets = new Float64Array(3 * this.endParents.length);
    es.offsets.forEach((o, e) => this.endOffsets.set(o, 3 * e));
    this.forward = sk.forward || [0, 0, 1];
    // parents before children (the header's order is a BVH order, but do not rely on it)
    const order = [], seen = new Uint8Array(J);
    const visit = (j) => {
      if (seen[j]) return;
      seen[j] = 1;
      if (this.parents[j] >= 0) visit(this.parents[j]);
      order.push(j);
    };
    for (let j = 0; j < J; j++) visit(j);
    this.order = order;
    this.positions = new Float64Array(3 * J);
    this.rotations = new Float64Array(4 * J);
    this.ends = new Float64Array(3 * this.endParents.length);
    this._tmp = new Float64Array(3);
  }

  /** World positions of every joint and end site (this.positions, this.ends). */
  pose(frame) {
    const P = this.positions, R = this.rotations, tmp = this._tmp;
    const q = frame ? frame.rotations : null;
    const tr = frame ? frame.translations : null;
    for (const j of this.order) {
      const p = this.parents[j];
      if (q) {
        if (p < 0) R.set(q.subarray(4 * j, 4 * j + 4), 4 * j);
        else qmul(R, 4 * p, q, 4 * j, R, 4 * j);
      } else {
        R[4 * j] = 1; R[4 * j + 1] = 0; R[4 * j + 2] = 0; R[4 * j + 3] = 0;
      }
      if (p < 0) {
        const t = frame ? frame.root : this.offsets.subarray(3 * j, 3 * j + 3);
        P[3 * j] = t[0]; P[3 * j + 1] = t[1]; P[3 * j + 2] = t[2];
      } else {
        const src = tr || this.offsets;
        qrot(R, 4 * p, src, 3 * j, tmp, 0);
        P[3 * j] = P[3 * p] + tmp[0];
        P[3 * j + 1] = P[3 * p + 1] + tmp[1];
        P[3 * j + 2] = P[3 * p + 2] + tmp[2];
      }
    }
    for (let e = 0; e < this.endParents.length; e++) {
      const j = this.endParents[e];
      qrot(R, 4 * j, this.endOffsets, 3 * e, tmp, 0);
      this.ends[3 * e] = P[3 * j] + tmp[0];
      this.ends[3 * e + 1] = P[3 * j + 1] + tmp[1];
      this.ends[3 * e + 2] = P[3 * j + 2] + tmp[2];
    }
  }

  /** Bones as [from, to] pairs of ('j', index) / ('e', index) points. */
  segments() {
    const out = [];
    for (let j = 0; j < this.J; j++) {
      if (this.parents[j] >= 0) out.push({a: ['j', this.parents[j]], b: ['j', j], joint: j});
    }
    for (let e = 0; e < this.endParents.length; e++) {
      out.push({a: ['j', this.endParents[e]], b: ['e', e], joint: this.endParents[e], end: true});
    }
    return out;
  }

  point(ref, out, oi = 0) {
    const src = ref[0] === 'j' ? this.positions : this.ends;
    out[oi] = src[3 * ref[1]]; out[oi + 1] = src[3 * ref[1] + 1]; out[oi + 2] = src[3 * ref[1] + 2];
    return out;
  }

  /** Bounding box of the current pose: [minx, miny, minz, maxx, maxy, maxz]. */
  bounds() {
    const b = [Infinity, Infinity, Infinity, -Infinity, -Infinity, -Infinity];
    for (const arr of [this.positions, this.ends]) {
      for (let i = 0; i < arr.length; i += 3) {
        for (let k = 0; k < 3; k++) {
          b[k] = Math.min(b[k], arr[i + k]);
          b[k + 3] = Math.max(b[k + 3], arr[i + k]);
        }
      }
    }
    return b;
  }
}

// ------------------------------------------------------------------ the figure
const COLORS = {body: 0xd9b38c, spine: 0x8a6f59, joint: 0x5a4a3c, head: 0xe8c39e, eye: 0x2b2420,
                nose: 0xc99a74};

/** A frame rate for people: 24, 29.97, 30 (not 23.999808001535985). */
export function formatFps(fps) {
  const x = Number(fps);
  if (!Number.isFinite(x)) return String(fps);
  const r = Math.round(x);
  return Math.abs(x - r) < 0.01 ? String(r) : x.toFixed(2).replace(/0+$/, '').replace(/\.$/, '');
}

/** The skeleton's size: the largest extent of its rest pose (any units, any up axis). */
function restSize(sk) {
  const b = sk.bounds();
  return Math.max(b[3] - b[0], b[4] - b[1], b[5] - b[2], 1e-6);
}

/**
 * One character's meshes (a capsule per bone, a ball per joint, a head with eyes and a nose
 * so that nods and gaze are seen), added to `parent` (a scene or a group) and posed by
 * update(frame). `size`: the rig's own size (rest pose extent), so that any units work.
 */
export class Body {
  constructor(THREE, parent, header, {tint = null} = {}) {
    this.THREE = THREE;
    const sk = this.sk = new Skeleton(header.skeleton);
    sk.pose(null);
    const b = sk.bounds();
    this.restBounds = b;
    this.height = restSize(sk);
    this.floorY = b[1];
    this.center = [(b[0] + b[3]) / 2, (b[1] + b[4]) / 2, (b[2] + b[5]) / 2];
    this.segs = sk.segments();
    this._a = new Float64Array(3);
    this._b = new Float64Array(3);
    this._q = new Float64Array(3);
    const H = this.height;
    const {chain, head} = this._spineChain();
    const cyl = new THREE.CylinderGeometry(1, 1, 1, 14, 1);
    const ball = new THREE.SphereGeometry(1, 18, 12);
    const mat = (c) => new THREE.MeshStandardMaterial({color: c, roughness: 0.75});
    const body = tint === null ? COLORS.body : tint;
    const mBody = mat(body), mSpine = mat(COLORS.spine), mJoint = mat(COLORS.joint);
    this.meshes = [];
    this.boneMeshes = this.segs.map((s) => {
      const torso = chain.has(s.joint) && (s.b[0] === 'j' ? chain.has(s.b[1]) : false);
      const m = new THREE.Mesh(cyl, torso ? mSpine : mBody);
      s.radius = (torso ? 0.032 : 0.02) * H;
      parent.add(m);
      this.meshes.push(m);
      return m;
    });
    this.jointMeshes = [];
    for (let j = 0; j < sk.J; j++) {
      const m = new THREE.Mesh(ball, mJoint);
      const r = 0.026 * H;
      m.scale.set(r, r, r);
      parent.add(m);
      this.meshes.push(m);
      this.jointMeshes.push(m);
    }
    // the head: a ball on the head joint's end site (or on the head joint itself), with a face
    this.headJoint = head;
    this.headEnd = Array.from(sk.endParents).indexOf(head);
    this.headMesh = new THREE.Mesh(ball, mat(COLORS.head));
    const hr = this.headRadius = 0.065 * H;
    this.headMesh.scale.set(hr, hr * 1.15, hr);
    parent.add(this.headMesh);
    this.meshes.push(this.headMesh);
    const mEye = mat(COLORS.eye), mNose = mat(COLORS.nose);
    // face points in the head joint's frame: at rest every joint rotation is the identity, so
    // the rest pose's facing direction is the face's direction in that frame
    const f = sk.forward, side = [f[2], 0, -f[0]];
    const at = (fw, up, sd) => [f[0] * fw + side[0] * sd, up, f[2] * fw + side[2] * sd];
    this.face = [
      {mesh: new THREE.Mesh(ball, mEye), at: at(0.86 * hr, 0.2 * hr, 0.36 * hr), r: 0.17 * hr},
      {mesh: new THREE.Mesh(ball, mEye), at: at(0.86 * hr, 0.2 * hr, -0.36 * hr), r: 0.17 * hr},
      {mesh: new THREE.Mesh(ball, mNose), at: at(1.0 * hr, -0.12 * hr, 0), r: 0.2 * hr},
    ];
    for (const p of this.face) {
      p.mesh.scale.set(p.r, p.r, p.r);
      p.local = Float64Array.from(p.at);
      parent.add(p.mesh);
      this.meshes.push(p.mesh);
    }
    this._up = new THREE.Vector3(0, 1, 0);
    this._dir = new THREE.Vector3();
    this.frames = 0;
  }

  _spineChain() {
    // joints from the root to the head-like joint (or to the highest joint)
    const sk = this.sk;
    let top = sk.names.findIndex((n) => /head/i.test(n));
    if (top < 0) {
      let best = -Infinity;
      for (let j = 0; j < sk.J; j++) {
        if (sk.positions[3 * j + 1] > best) { best = sk.positions[3 * j + 1]; top = j; }
      }
    }
    const chain = new Set();
    for (let j = top; j >= 0; j = sk.parents[j]) chain.add(j);
    return {chain, head: top};
  }

  /** Pose the meshes for a frame (null: the rest pose). */
  update(frame) {
    const sk = this.sk, a = this._a, b = this._b, dir = this._dir;
    sk.pose(frame);
    this.frames++;
    this.segs.forEach((s, i) => {
      sk.point(s.a, a); sk.point(s.b, b);
      const m = this.boneMeshes[i];
      dir.set(b[0] - a[0], b[1] - a[1], b[2] - a[2]);
      const len = dir.length();
      m.visible = len > 1e-9;
      if (!m.visible) return;
      dir.divideScalar(len);
      m.position.set((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, (a[2] + b[2]) / 2);
      m.quaternion.setFromUnitVectors(this._up, dir);
      m.scale.set(s.radius, len, s.radius);
    });
    for (let j = 0; j < sk.J; j++) {
      this.jointMeshes[j].position.set(sk.positions[3 * j], sk.positions[3 * j + 1],
                                       sk.positions[3 * j + 2]);
    }
    if (this.headJoint < 0) return;
    const h = this.headJoint;
    sk.point(['j', h], a);
    let cx = a[0], cy = a[1] + 0.06 * this.height, cz = a[2];
    if (this.headEnd >= 0) {
      sk.point(['e', this.headEnd], b);
      cx = (a[0] + b[0]) / 2; cy = (a[1] + b[1]) / 2; cz = (a[2] + b[2]) / 2;
      dir.set(b[0] - a[0], b[1] - a[1], b[2] - a[2]).normalize();
      this.headMesh.quaternion.setFromUnitVectors(this._up, dir);
    }
    this.headMesh.position.set(cx, cy, cz);
    // the face turns with the head joint's world rotation
    for (const p of this.face) {
      qrot(sk.rotations, 4 * h, p.local, 0, this._q, 0);
      p.mesh.position.set(cx + this._q[0], cy + this._q[1], cz + this._q[2]);
    }
  }

  /** World position of the face (the nose), for tests: [x, y, z]. */
  facePoint() {
    const p = this.face[2].mesh.position;
    return [p.x, p.y, p.z];
  }

  /** Bounding box of the current pose (joints, end sites and the head ball). */
  bounds() {
    const b = this.sk.bounds();
    const p = this.headMesh.position, r = 1.2 * this.headRadius;
    b[0] = Math.min(b[0], p.x - r); b[1] = Math.min(b[1], p.y - r); b[2] = Math.min(b[2], p.z - r);
    b[3] = Math.max(b[3], p.x + r); b[4] = Math.max(b[4], p.y + r); b[5] = Math.max(b[5], p.z + r);
    return b;
  }
}

/**
 * The camera distance that shows a box of half-extents (hx, hy) whole, with a margin, for
 * a perspective camera of vertical field of view `fovDeg` and this aspect ratio.
 */
function fitDistance(hx, hy, hz, fovDeg, aspect, margin = 1.15) {
  const v = Math.tan((fovDeg * Math.PI) / 360);
  const h = v * Math.max(aspect, 1e-3);
  return margin * Math.max(hy / v, hx / h) + hz;
}

/**
 * The character: a Body drawn with three.js (a 2D canvas front view when WebGL is not
 * available). The camera frames the whole character from the bounds of what it plays (kept
 * over the last seconds), so that any rig's size, units and rest pose are seen whole.
 */
export class Figure {
  constructor(THREE, container, header) {
    this.THREE = THREE;
    this.container = container;
    this.header = header;
    this.sk = new Skeleton(header.skeleton);
    this.sk.pose(null);
    this.height = restSize(this.sk);
    this.frames = 0;
    container.textContent = '';
    try {
      this._initGL();
      this.mode = 'webgl';
    } catch (err) {
      console.warn('kinesics: WebGL unavailable, drawing a 2D view', err);
      this._init2D();
      this.mode = '2d';
    }
    this._ro = new ResizeObserver(() => this.resize());
    this._ro.observe(container);
    this.resize();
    this.render(null);
  }

  _initGL() {
    const THREE = this.THREE;
    const canvas = document.createElement('canvas');
    const gl = canvas.getContext('webgl2') || canvas.getContext('webgl');
    if (!gl) throw new Error('no WebGL context');
    const renderer = new THREE.WebGLRenderer({canvas, context: gl, antialias: true,
                                              preserveDrawingBuffer: true});
    renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.container.appendChild(canvas);
    this.canvas = canvas;
    this.renderer = renderer;
    const scene = new THREE.Scene();
    scene.background = new THREE.Color(0xf3f1ec);
    this.body = new Body(THREE, scene, this.header);
    this.sk = this.body.sk;
    const H = this.height = this.body.height;
    this.floorY = this.body.floorY;
    scene.add(new THREE.HemisphereLight(0xffffff, 0x8d7f70, 2.2));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(H, 3 * H, 2 * H);
    scene.add(sun);
    const grid = new THREE.GridHelper(6 * H, 24, 0xb9b2a6, 0xd8d3ca);
    grid.position.y = this.floorY;
    scene.add(grid);
    this.grid = grid;
    // a soft contact shadow under the root, so that the feet are seen to stand on the floor
    const shadow = new THREE.Mesh(new THREE.CircleGeometry(0.22 * H, 32),
                                  new THREE.MeshBasicMaterial({color: 0x000000, transparent: true,
                                                               opacity: 0.12, depthWrite: false}));
    shadow.rotation.x = -Math.PI / 2;
    shadow.position.y = this.floorY + 0.001 * H;
    scene.add(shadow);
    this.shadow = shadow;
    this.scene = scene;
    this.camera = new THREE.PerspectiveCamera(32, 1, H / 100, H * 100);
    this.box = null;  // bounds of the poses shown lately: what the camera frames
    const c = this.body.center;
    this.target = new THREE.Vector3(c[0], c[1], c[2]);
    this.dist = null;
  }

  _init2D() {
    const canvas = document.createElement('canvas');
    this.container.appendChild(canvas);
    this.canvas = canvas;
    this.ctx2d = canvas.getContext('2d');
    this.floorY = this.sk.bounds()[1];
  }

  resize() {
    const w = Math.max(this.container.clientWidth, 10);
    const h = Math.max(this.container.clientHeight, 10);
    if (this.renderer) {
      this.renderer.setSize(w, h, true);
      this.camera.aspect = w / h;
      this.camera.updateProjectionMatrix();
    } else {
      const dpr = window.devicePixelRatio || 1;
      this.canvas.width = w * dpr; this.canvas.height = h * dpr;
      this.canvas.style.width = w + 'px'; this.canvas.style.height = h + 'px';
    }
    if (this.lastFrame !== undefined) this.render(this.lastFrame);
  }

  /** Draw a frame (null: the rest pose). */
  render(frame) {
    this.lastFrame = frame;
    this.frames++;
    if (this.mode === 'webgl') this._renderGL(frame);
    else { this.sk.pose(frame); this._render2D(); }
  }

  _renderGL(frame) {
    const body = this.body;
    body.update(frame);
    // the box the camera frames: grows at once to what is shown, shrinks slowly
    const b = body.bounds();
    if (!this.box) this.box = b.slice();
    for (let k = 0; k < 3; k++) {
      this.box[k] = Math.min(b[k], this.box[k] + 0.01 * (b[k] - this.box[k]));
      this.box[k + 3] = Math.max(b[k + 3], this.box[k + 3] + 0.01 * (b[k + 3] - this.box[k + 3]));
    }
    const bx = this.box, H = this.height, f = body.sk.forward;
    const t = this.target;
    const cx = (bx[0] + bx[3]) / 2, cy = (bx[1] + bx[4]) / 2, cz = (bx[2] + bx[5]) / 2;
    const a = frame ? 0.1 : 1;
    t.x += (cx - t.x) * a; t.y += (cy - t.y) * a; t.z += (cz - t.z) * a;
    const hx = (bx[3] - bx[0]) / 2, hy = (bx[4] - bx[1]) / 2, hz = (bx[5] - bx[2]) / 2;
    const cam = this.camera;
    const d = fitDistance(Math.max(hx, hz), hy, Math.max(hx, hz), cam.fov, cam.aspect);
    this.dist = this.dist === null || !frame ? d : this.dist + (d - this.dist) * 0.1;
    const dist = this.dist, side = [f[2], 0, -f[0]];
    // in front of the character (the rest pose's facing), a little to its side and above
    const n = Math.hypot(1, 0.45, 0.12);
    cam.position.set(t.x + (f[0] + side[0] * 0.45) * dist / n, t.y + 0.12 * dist / n,
                     t.z + (f[2] + side[2] * 0.45) * dist / n);
    cam.lookAt(t.x, t.y, t.z);
    cam.near = dist / 100; cam.far = dist * 100;
    cam.updateProjectionMatrix();
    const r0 = frame ? frame.root : body.sk.positions;
    this.shadow.position.x = r0[0];
    this.shadow.position.z = r0[2];
    this.grid.position.x = Math.round(t.x / (H / 4)) * (H / 4);
    this.grid.position.z = Math.round(t.z / (H / 4)) * (H / 4);
    this.renderer.render(this.scene, cam);
  }

  _render2D() {
    // front view: x along the character's right, y up
    const sk = this.sk, c = this.ctx2d, W = this.canvas.width, Hh = this.canvas.height;
    const f = sk.forward, right = [f[2], 0, -f[0]];
    const s = (0.85 * Hh) / this.height;
    const r0 = sk.positions;
    const px = (p, i) => W / 2 + s * ((p[i] - r0[0]) * right[0] + (p[i + 2] - r0[2]) * right[2]);
    const py = (p, i) => Hh - 0.06 * Hh - s * (p[i + 1] - this.floorY);
    c.fillStyle = '#f3f1ec'; c.fillRect(0, 0, W, Hh);
    c.lineCap = 'round'; c.strokeStyle = '#8a6f59'; c.lineWidth = 0.025 * s * this.height;
    c.beginPath();
    for (const seg of sk.segments()) {
      const A = seg.a[0] === 'j' ? sk.positions : sk.ends, ia = 3 * seg.a[1];
      const B = seg.b[0] === 'j' ? sk.positions : sk.ends, ib = 3 * seg.b[1];
      c.moveTo(px(A, ia), py(A, ia)); c.lineTo(px(B, ib), py(B, ib));
    }
    c.stroke();
  }

  dispose() {
    this._ro.disconnect();
    if (this.renderer) this.renderer.dispose();
    this.container.textContent = '';
  }
}

const TINTS = [0xd9b38c, 0x9fb7c9, 0xc7a3b8, 0xa9c29a, 0xd6c08a, 0xb0a4d0, 0xe0a98c, 0x9cc7c0];

/**
 * An audience: every character in one scene, seated in rows facing the speaker (the camera),
 * each drawn from its own skeleton and scaled to one height whatever its rig's units.
 * add(header) seats the next character; render(i, frame) poses one; draw() renders.
 */
export class Room {
  constructor(THREE, container, n) {
    this.THREE = THREE;
    this.container = container;
    this.n = n;
    this.cols = Math.min(n, n <= 4 ? n : Math.ceil(n / Math.ceil(n / 5)));
    this.rows = Math.ceil(n / this.cols);
    const canvas = document.createElement('canvas');
    const gl = canvas.getContext('webgl2') || canvas.getContext('webgl');
    if (!gl) throw new Error('the audience needs WebGL');
    this.renderer = new THREE.WebGLRenderer({canvas, context: gl, antialias: true,
                                             preserveDrawingBuffer: true});
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    container.prepend(canvas);
    this.canvas = canvas;
    this.mode = 'webgl';
    const scene = this.scene = new THREE.Scene();
    scene.background = new THREE.Color(0xf3f1ec);
    scene.add(new THREE.HemisphereLight(0xffffff, 0x8d7f70, 2.2));
    const sun = new THREE.DirectionalLight(0xffffff, 1.5);
    sun.position.set(2, 5, 4);
    scene.add(sun);
    this.spacing = 0.75; // metres between seats, characters scaled to 1 unit tall
    const W = this.cols * this.spacing, D = this.rows * 1.1;
    const floor = new THREE.GridHelper(Math.max(W, D) + 3, 24, 0xb9b2a6, 0xd8d3ca);
    floor.position.z = -D / 2;
    scene.add(floor);
    this.camera = new THREE.PerspectiveCamera(38, 1, 0.05, 100);
    this.seats = [];
    this.raycaster = new THREE.Raycaster();
    this._ro = new ResizeObserver(() => this.resize());
    this._ro.observe(container);
    this.resize();
  }

  /** Where seat i is: [x, z] (row 0 in front, rows staggered). */
  seat(i) {
    const r = Math.floor(i / this.cols), c = i % this.cols;
    const inRow = Math.min(this.cols, this.n - r * this.cols);
    const x = (c - (inRow - 1) / 2) * this.spacing + (r % 2 ? this.spacing / 4 : 0);
    return [x, -r * 1.1];
  }

  add(header, i) {
    const THREE = this.THREE;
    const outer = new THREE.Group(), inner = new THREE.Group();
    outer.add(inner);
    this.scene.add(outer);
    const body = new Body(THREE, inner, header, {tint: TINTS[i % TINTS.length]});
    const s = 1 / body.height;
    inner.scale.set(s, s, s);
    // face the speaker: the rig's facing direction turned to +z (towards the camera)
    const f = body.sk.forward;
    outer.rotation.y = -Math.atan2(f[0], f[2]);
    const [x, z] = this.seat(i);
    outer.position.set(x, 0, z);
    const c = body.center;
    const seat = {body, outer, inner, anchor: [c[0], c[2]], floorY: body.floorY, index: i,
                  selected: false, tint: TINTS[i % TINTS.length]};
    inner.position.set(-c[0] * s, -body.floorY * s, -c[2] * s);
    for (const m of body.meshes) m.userData.character = i;
    this.seats[i] = seat;
    body.update(null);
    return seat;
  }

  /** Pose character i; its root is kept on its seat (the seat follows the root slowly). */
  render(i, frame) {
    this.renderOne(i, frame);
  }

  renderOne(i, frame) {
    const seat = this.seats[i];
    if (!seat) return;
    seat.body.update(frame);
    const r = frame.root, s = 1 / seat.body.height;
    seat.anchor[0] += (r[0] - seat.anchor[0]) * 0.05;
    seat.anchor[1] += (r[2] - seat.anchor[1]) * 0.05;
    seat.inner.position.set(-seat.anchor[0] * s, -seat.floorY * s, -seat.anchor[1] * s);
  }

  select(i) {
    for (const seat of this.seats) {
      if (!seat) continue;
      const on = seat.index === i;
      seat.outer.scale.setScalar(on ? 1.06 : 1);
      seat.selected = on;
    }
  }

  /** The character under a point of the canvas (client coordinates), or -1. */
  pick(clientX, clientY) {
    const rect = this.canvas.getBoundingClientRect();
    const p = new this.THREE.Vector2(((clientX - rect.left) / rect.width) * 2 - 1,
                                     -((clientY - rect.top) / rect.height) * 2 + 1);
    this.raycaster.setFromCamera(p, this.camera);
    const hits = this.raycaster.intersectObjects(this.scene.children, true);
    const hit = hits.find((h) => h.object.userData.character !== undefined);
    return hit ? hit.object.userData.character : -1;
  }

  /** Screen position (client coordinates) of the top of character i's head. */
  screenOf(i) {
    const seat = this.seats[i];
    if (!seat) return null;
    const v = seat.body.headMesh.getWorldPosition(new this.THREE.Vector3());
    v.y += 0.12;
    v.project(this.camera);
    const rect = this.canvas.getBoundingClientRect();
    return [rect.left + (v.x + 1) / 2 * rect.width, rect.top + (1 - v.y) / 2 * rect.height];
  }

  resize() {
    const w = Math.max(this.container.clientWidth, 10);
    const h = Math.max(this.container.clientHeight, 10);
    this.renderer.setSize(w, h, true);
    const cam = this.camera;
    cam.aspect = w / h;
    // frame every seat: the room's half-width and depth, from the speaker's place
    const W = (this.cols - 1) * this.spacing / 2 + 0.6 + this.spacing / 4;
    const D = (this.rows - 1) * 1.1;
    const d = fitDistance(W, 0.75 + 0.12 * this.rows, 0, cam.fov, cam.aspect, 1.05);
    cam.position.set(0, 1.25 + 0.18 * this.rows, d + 0.3);
    cam.lookAt(0, 0.45, -D / 2);
    cam.updateProjectionMatrix();
  }

  draw() {
    this.renderer.render(this.scene, this.camera);
  }

  dispose() {
    this._ro.disconnect();
    this.renderer.dispose();
    this.canvas.remove();
  }
}

// ------------------------------------------------------------------ the strip chart
function featureIndex(names, exact, word) {
  let i = names.indexOf(exact);
  if (i < 0) i = names.findIndex((n) => n.includes(word));
  return i;
}

/**
 * A strip chart of the last `seconds` of voice features: pitch (Hz), intensity (dB), and the
 * discrete (selected, thresholded) features of the frames' combinations; transition edges
 * shaded, decisions ticked, presses marked.
 */
export class StripChart {
  constructor(canvas, header, {seconds = 10} = {}) {
    this.canvas = canvas;
    this.ctx = canvas.getContext('2d');
    this.seconds = seconds;
    this.fps = header.fps;
    const raw = header.features.raw || [];
    this.iPitch = featureIndex(raw, 'pitch_mean', 'pitch');
    this.iInt = featureIndex(raw, 'intensity_mean', 'intensity');
    this.selected = header.features.selected || [];
    this.levels = (header.features.thresholds || []).map((t) => t.length + 1);
    this.combos = header.features.combinations || [];
    this.cap = Math.ceil(seconds * this.fps) + 2;
    this.reset();
  }

  reset() {
    this.rows = [];
    this.marks = [];
  }

  /** Values of one frame: {time, pitch, intensity, levels, transition, decision}. */
  values(frame) {
    const f = frame.features;
    const pitch = this.iPitch >= 0 && this.iPitch < f.length ? f[this.iPitch] : NaN;
    const intensity = this.iInt >= 0 && this.iInt < f.length ? f[this.iInt] : NaN;
    return {time: frame.time, index: frame.index, pitch, intensity,
            levels: this.combos[frame.combination] || [], combination: frame.combination,
            transition: frame.transition, decision: frame.decision};
  }

  push(frame) {
    const v = this.values(frame);
    this.rows.push(v);
    if (this.rows.length > 2 * this.cap) this.rows.splice(0, this.rows.length - this.cap);
    return v;
  }

  mark(time, label) {
    this.marks.push({time, label});
    if (this.marks.length > 200) this.marks.shift();
  }

  draw() {
    const cv = this.canvas, dpr = window.devicePixelRatio || 1;
    const w = Math.max(cv.clientWidth, 50), h = Math.max(cv.clientHeight, 50);
    if (cv.width !== Math.round(w * dpr) || cv.height !== Math.round(h * dpr)) {
      cv.width = Math.round(w * dpr); cv.height = Math.round(h * dpr);
    }
    const c = this.ctx;
    c.setTransform(dpr, 0, 0, dpr, 0, 0);
    c.fillStyle = '#fff'; c.fillRect(0, 0, w, h);
    const rows = this.rows;
    const tEnd = rows.length ? rows[rows.length - 1].time : 0;
    const t0 = Math.max(0, tEnd - this.seconds), t1 = Math.max(this.seconds, tEnd);
    const X = (t) => 40 + ((t - t0) / (t1 - t0)) * (w - 48);
    const nd = this.selected.length;
    const discH = Math.min(22, (h * 0.3) / Math.max(nd, 1));
    const contH = (h - 18 - nd * (discH + 4)) / 2;
    const panels = [
      {name: 'pitch', unit: 'Hz', key: 'pitch', top: 4, h: contH - 6, color: '#1f6fb2', min: 40,
       ok: (x) => Number.isFinite(x) && x > 0},
      {name: 'intensity', unit: 'dB', key: 'intensity', top: contH + 2, h: contH - 6,
       color: '#c0582b', min: 6, ok: Number.isFinite},
    ];
    const vis = rows.filter((r) => r.time >= t0);
    // transition edges shaded across the whole chart, decisions ticked
    c.fillStyle = 'rgba(120, 90, 200, 0.10)';
    for (const r of vis) if (r.transition) c.fillRect(X(r.time), 0, Math.max(1, X(r.time + 1 / this.fps) - X(r.time)), h - 14);
    c.fillStyle = '#777';
    for (const r of vis) if (r.decision) c.fillRect(X(r.time), h - 16, 1, 6);
    c.font = '11px system-ui, sans-serif';
    const label = (text, x, y, color) => {  // on a white box, readable over the data
      c.fillStyle = 'rgba(255, 255, 255, 0.85)';
      c.fillRect(x - 2, y - 10, c.measureText(text).width + 4, 13);
      c.fillStyle = color;
      c.fillText(text, x, y);
    };
    for (const p of panels) {
      const vals = vis.map((r) => r[p.key]).filter(p.ok);
      let lo = Math.min(...vals), hi = Math.max(...vals);
      if (!vals.length) { lo = 0; hi = 1; }
      if (hi - lo < p.min) { const m = (hi + lo) / 2; lo = m - p.min / 2; hi = m + p.min / 2; }
      const Y = (x) => p.top + p.h - ((x - lo) / (hi - lo)) * p.h;
      c.strokeStyle = '#eee'; c.strokeRect(40, p.top, w - 48, p.h);
      c.strokeStyle = p.color; c.lineWidth = 1.5; c.beginPath();
      let pen = false;
      for (const r of vis) {
        const x = r[p.key];
        if (!p.ok(x)) { pen = false; continue; }
        if (pen) c.lineTo(X(r.time), Y(x)); else c.moveTo(X(r.time), Y(x));
        pen = true;
      }
      c.stroke();
      const last = vis.length ? vis[vis.length - 1][p.key] : NaN;
      label(`${p.name} ${p.ok(last) ? last.toFixed(0) : '-'} ${p.unit}`, 44, p.top + 11, p.color);
      if (vals.length) {
        c.fillStyle = '#999';
        c.fillText(hi.toFixed(0), 2, p.top + 9);
        c.fillText(lo.toFixed(0), 2, p.top + p.h);
      }
    }
    // discrete features: one step row each (level 0 at the bottom)
    this.selected.forEach((name, k) => {
      const top = 2 * contH + k * (discH + 4), L = Math.max(this.levels[k] || 2, 2);
      c.strokeStyle = '#eee'; c.strokeRect(40, top, w - 48, discH);
      c.fillStyle = '#2e8b57';
      for (const r of vis) {
        const lv = r.levels[k];
        if (lv === undefined) continue;
        const hh = ((lv + 1) / L) * discH;
        c.fillRect(X(r.time), top + discH - hh, Math.max(1, X(r.time + 1 / this.fps) - X(r.time)), hh);
      }
      const last = vis.length ? vis[vis.length - 1].levels[k] : undefined;
      label(`${name} = ${last === undefined ? '-' : `${last} of 0..${L - 1}`}`, 44, top + 11, '#333');
    });
    // presses
    for (const m of this.marks) {
      if (m.time < t0) continue;
      c.fillStyle = m.label === 'good' ? '#2e8b57' : m.label === 'bad' ? '#d49a00' : '#c0392b';
      c.fillRect(X(m.time) - 1, 0, 2, h - 14);
    }
    c.fillStyle = '#999';
    for (let t = Math.ceil(t0); t <= t1; t += Math.max(1, Math.round(this.seconds / 5))) {
      c.fillText(`${t}s`, Math.min(X(t) - 6, w - 22), h - 1);
    }
  }
}

// ------------------------------------------------------------------ base64 and recordings
/** A base64 string -> an ArrayBuffer. */
export function fromBase64(text) {
  const s = atob(text.replace(/\s+/g, ''));
  const out = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
  return out.buffer;
}

/**
 * Play a recorded result (the page of `kinesics generate --html`): the figure, the strip
 * chart, the edge kind and the audio, with play / pause and a time slider. `data`: {header,
 * frames (ArrayBuffer of consecutive frame messages), audio (ArrayBuffer or null), title}.
 */
/** Frame access of one character's recording: frames [offset, offset + n * size). */
function recording(buffer, offset, count) {
  let size = 0, n = 0;
  if (buffer.byteLength >= offset + HEADER_BYTES && count !== 0) {  // the first frame's layout
    const f0 = decodeFrame(buffer, offset);
    size = frameBytes(f0.joints, f0.features.length, f0.translations !== null);
    n = count === undefined ? Math.floor((buffer.byteLength - offset) / size) : count;
  }
  const cache = new Array(n);
  return {n, bytes: n * size,
          at: (i) => cache[i] || (cache[i] = decodeFrame(buffer, offset + i * size))};
}

export function playRecording(THREE, root, data) {
  const header = data.header;
  const $ = (sel) => root.querySelector(sel);
  // an audience (generate --html --audience N): every character's frames in turn, one room
  const cast = header.audience || null;
  const recs = [];
  if (cast) {
    let o = 0;
    for (const h of cast) { const r = recording(data.frames, o, h.frames); recs.push(r); o += r.bytes; }
  } else {
    recs.push(recording(data.frames, 0));
  }
  const n = recs[0].n;
  const frameAt = recs[0].at;
  let figure;
  if (cast) {
    figure = new Room(THREE, $('#figure'), cast.length);
    cast.forEach((h, i) => figure.add(h, i));
    figure.render = (f, i) => {
      recs.forEach((r, c) => { if (i < r.n) figure.renderOne(c, r.at(i)); });
      figure.draw();
    };
  } else {
    figure = new Figure(THREE, $('#figure'), header);
  }
  const chart = new StripChart($('#chart'), header);
  const duration = n / header.fps;
  const state = window.kinesics = {
    header, frames: n, duration, frame: -1, playing: false, rendered: 0, audio: null,
    renderer: figure.mode, figure, characters: cast ? cast.length : 1,
  };
  const btn = $('#play'), slider = $('#seek'), clock = $('#clock');
  slider.max = String(Math.max(n - 1, 0));
  let ctx = null, buffer = null, source = null, t0 = 0, offset = 0, shown = -1;
  if (data.audio) {
    try {
      ctx = new AudioContext();
      ctx.decodeAudioData(data.audio.slice(0)).then((b) => {
        buffer = b;
        state.audio = {duration: b.duration, sampleRate: b.sampleRate};
        if (state.playing) { offset = now(); t0 = performance.now(); startAudio(); }
      }, (err) => { state.audio = {error: String(err)}; });
    } catch (err) {
      state.audio = {error: String(err)};
    }
  }
  const now = () => (state.playing ? offset + (performance.now() - t0) / 1000 : offset);
  const startAudio = () => {
    if (!ctx || !buffer) return;
    ctx.resume();
    source = ctx.createBufferSource();
    source.buffer = buffer;
    source.connect(ctx.destination);
    source.start(0, Math.min(offset, buffer.duration));
  };
  const stopAudio = () => {
    if (source) { try { source.stop(); } catch (_) { /* not started */ } source = null; }
  };
  const play = () => {
    if (state.playing) return;
    if (offset >= duration - 1e-6) { offset = 0; chart.reset(); shown = -1; }
    state.playing = true; t0 = performance.now(); startAudio();
    btn.textContent = 'pause';
  };
  const pause = () => {
    if (!state.playing) return;
    offset = now(); state.playing = false; stopAudio();
    btn.textContent = 'play';
  };
  const seek = (t) => {
    const was = state.playing;
    pause();
    offset = Math.max(0, Math.min(t, duration));
    chart.reset(); shown = -1;
    if (was) play();
  };
  btn.addEventListener('click', () => (state.playing ? pause() : play()));
  slider.addEventListener('input', () => seek(Number(slider.value) / header.fps));
  document.addEventListener('keydown', (ev) => {
    if (ev.key === ' ' && ev.target.tagName !== 'INPUT') { ev.preventDefault(); btn.click(); }
  });
  const fmt = (t) => `${Math.floor(t / 60)}:${(t % 60).toFixed(1).padStart(4, '0')}`;
  const tick = () => {
    let t = now();
    if (t >= duration) { t = duration; if (state.playing) pause(); offset = duration; }
    const i = Math.min(n - 1, Math.max(0, Math.floor(t * header.fps + 1e-6)));
    if (n && i !== shown) {
      const from = shown < 0 || i < shown ? Math.max(0, i - chart.cap) : shown + 1;
      for (let k = from; k <= i; k++) chart.push(frameAt(k));
      const f = frameAt(i);
      figure.render(f, i);
      chart.draw();
      shown = i;
      state.frame = i; state.rendered++;
      slider.value = String(i);
      $('#edge').textContent = `${edgeKind(f)} (edge ${f.edge})`;
      $('#edge').className = edgeKind(f);
      clock.textContent = `${fmt(t)} / ${fmt(duration)}`;
    }
    requestAnimationFrame(tick);
  };
  $('#title').textContent = data.title || 'kinesics';
  requestAnimationFrame(tick);
  return state;
}
