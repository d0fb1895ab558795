// The audience page of `kinesics serve` (/?audience=N): one audio stream, N listeners, each a
// session of its own (docs/protocol.md, "Audience mode"), seated in one room (viewer.js Room).
import * as THREE from './vendor/three/three.module.min.js';
import {Room, decodeFrame, frameBytes, formatFps, FLAG_TRANSLATIONS} from './viewer.js';
import {captureMic, captureFile} from './capture.js';

const $ = (id) => document.getElementById(id);
const config = JSON.parse($('config').textContent || '{}');
const params = new URLSearchParams(location.search);
const N = Math.max(1, Math.min(64, parseInt(params.get('audience'), 10) || 3));
const SEED = Math.max(0, parseInt(params.get('seed'), 10) || 0);

// what a test (or the console) may read
const state = window.kinesics = {
  config, characters: N, headers: [], frames: new Array(N).fill(0),
  lastIndex: new Array(N).fill(-1), moved: new Array(N).fill(0), rendered: 0,
  selected: -1, acks: [], errors: [], events: 0, health: null, latencyMs: [], samplesSent: 0,
  capture: null, ended: null, room: null,
};

let room = null, ws = null, source = null, begun = false, pending = [], sampleRate = null;
const latest = new Array(N).fill(null), shown = new Array(N).fill(-1);
const sent = [];  // [end time of the audio sent (s), performance.now()]

function status(text, err = false) {
  $('status').textContent = text;
  $('status').className = err ? 'sub err' : 'sub';
}

function log(text, cls = '') {
  const li = document.createElement('li');
  li.textContent = text;
  if (cls) li.className = cls;
  $('log').prepend(li);
  while ($('log').children.length > 60) $('log').lastChild.remove();
}

function buttons(on) {
  for (const id of ['good', 'bad', 'very_bad', 'undo']) $(id).disabled = !on;
}

// ------------------------------------------------------------------ the connection
function connect(rate) {
  const token = params.get('token');
  const url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/ws` +
    (token ? `?token=${encodeURIComponent(token)}` : '');
  ws = new WebSocket(url);
  ws.binaryType = 'arraybuffer';
  begun = false;
  ws.onopen = () => {
    ws.send(JSON.stringify({type: 'start', protocol: 1, mode: 'audience', characters: N,
                            seed: SEED, sample_rate: rate, channels: 1, format: 'float32',
                            raw_features: false}));
    begun = true;
    for (const b of pending) send(b);
    pending = [];
  };
  ws.onmessage = (ev) => (typeof ev.data === 'string' ? onEvent(JSON.parse(ev.data))
                                                        : onFrames(ev.data));
  ws.onclose = (ev) => {
    buttons(false);
    if (!state.ended && ev.code !== 1000) status(`closed (${ev.code}) ${ev.reason || ''}`, true);
    stopSource();
  };
  ws.onerror = () => status('cannot connect to ' + url, true);
}

function send(samples) {
  ws.send(samples);
  state.samplesSent += samples.length;
  sent.push([state.samplesSent / sampleRate, performance.now()]);
  if (sent.length > 400) sent.splice(0, sent.length - 200);
}

// the microphone delivers 10 ms blocks: send 40 ms at a time (every message costs the server
// a pass over every character; 40 ms keeps that small at a latency of 15 ms on average)
const BLOCK_S = 0.04;
let acc = [], accN = 0;
function audio(samples, rate) {
  if (!ws) { sampleRate = rate; connect(rate); }
  acc.push(samples.slice());
  accN += samples.length;
  if (accN < BLOCK_S * rate) return;
  const block = new Float32Array(accN);
  let o = 0;
  for (const a of acc) { block.set(a, o); o += a.length; }
  acc = []; accN = 0;
  if (!begun) { pending.push(block); return; }
  if (ws.readyState === WebSocket.OPEN) send(block);
}

/** One binary message: frame records of every character, back to back. */
function onFrames(buf) {
  let o = 0, last = null;
  while (o + 48 <= buf.byteLength) {
    const v = new DataView(buf, o);
    const J = v.getUint16(2, true), D = v.getUint16(32, true);
    const size = frameBytes(J, D, (v.getUint8(1) & FLAG_TRANSLATIONS) !== 0);
    const f = decodeFrame(buf, o);
    f.character = v.getUint16(34, true);
    o += size;
    const i = f.character;
    if (i >= N) continue;
    const prev = latest[i];
    if (prev && prev.rotations.some((x, k) => Math.abs(x - f.rotations[k]) > 1e-4)) state.moved[i]++;
    latest[i] = f;
    state.frames[i]++;
    state.lastIndex[i] = f.index;
    last = f;
  }
  if (last) {
    const t = performance.now();
    while (sent.length > 1 && sent[0][0] < last.time - 1e-9) sent.shift();
    if (sent.length && sent[0][0] >= last.time - 1e-9) {
      state.latencyMs.push(t - sent[0][1]);
      if (state.latencyMs.length > 300) state.latencyMs.shift();
    }
  }
}

function onEvent(ev) {
  state.events++;
  switch (ev.type) {
    case 'header': onHeader(ev); break;
    case 'ack':
      state.acks.push(ev);
      log(`#${ev.press} ${ev.label} for ${name(ev.character)} at ${Number(ev.time_s).toFixed(2)} s: logged`);
      break;
    case 'undone': log(`undo #${ev.press} (${name(ev.character)})`); break;
    case 'error':
      state.errors.push(ev);
      log(`error ${ev.code}${ev.character !== undefined ? ` (${name(ev.character)})` : ''}: ${ev.message}`, 'error');
      if (ev.fatal) status(`closed: ${ev.code}`, true);
      break;
    case 'end': state.ended = ev.reason; status(`ended: ${ev.reason}`); break;
    default: break;
  }
}

function name(i) {
  const h = state.headers[i];
  return h ? `${i + 1} ${h.model}` : (i === undefined ? 'all' : String(i + 1));
}

function onHeader(h) {
  const i = h.character;
  state.headers[i] = h;
  if (!room) {
    room = state.room = new Room(THREE, $('room'), N);
    state.renderer = room.mode;
  }
  room.add(h, i);
  const tr = document.createElement('tr');
  tr.dataset.character = String(i);
  const col = `#${room.seats[i].tint.toString(16).padStart(6, '0')}`;
  tr.innerHTML = `<td><span class="swatch" style="background:${col}"></span>${i + 1}</td>` +
    `<td>${h.model}</td><td>${h.seed}</td><td class="doing">-</td><td class="voice">-</td>`;
  tr.addEventListener('click', () => select(state.selected === i ? -1 : i));
  $('cast').tBodies[0].appendChild(tr);
  const opt = document.createElement('option');
  opt.value = String(i);
  opt.textContent = `${i + 1} ${h.model}`;
  $('target').appendChild(opt);
  if (state.headers.filter(Boolean).length === N) {
    status(`${N} listeners · ${formatFps(h.fps)} fps · one voice`);
    buttons(true);
  }
}

function select(i) {
  state.selected = i;
  if (room) room.select(i);
  $('target').value = i < 0 ? 'all' : String(i);
  for (const tr of $('cast').tBodies[0].rows) {
    tr.classList.toggle('selected', Number(tr.dataset.character) === i);
  }
}

function describe(i) {
  const f = latest[i], h = state.headers[i];
  if (!f || !h) return {doing: '-', voice: '-'};
  const doing = `${f.gesture >= 0 ? 'nods · ' : ''}${f.transition ? 'shifts' : 'still'}`;
  const lv = (h.features.combinations || [])[f.combination] || [];
  const voice = (h.features.selected || []).map((n, k) => `${n}=${lv[k] ?? '?'}`).join(' ');
  return {doing, voice, nod: f.gesture >= 0};
}

// ------------------------------------------------------------------ sources and presses
function stopSource() {
  if (source) { const s = source; source = null; s.stop(); }
  $('stop').disabled = true;
}

async function startMic() {
  stopSource();
  source = await captureMic((x, rate) => audio(x, rate),
                            {worklet: params.get('capture') === 'worklet'});
  state.capture = source.capture;
  $('stop').disabled = false;
  status('microphone: ' + source.capture);
}

async function playFile(file) {
  stopSource();
  status(`decoding ${file.name}`);
  source = await captureFile(file, (x, rate) => audio(x, rate),
                             () => { if (ws) ws.send(JSON.stringify({type: 'stop'})); });
  state.capture = 'file';
  $('stop').disabled = false;
}

function press(label) {
  if (!ws || ws.readyState !== WebSocket.OPEN) return;
  const t = $('target').value;
  const msg = {type: 'press', label};
  if (t !== 'all') msg.character = Number(t);
  const f = state.selected >= 0 ? state.lastIndex[state.selected] : Math.max(...state.lastIndex);
  if (f >= 0) msg.frame = f;
  ws.send(JSON.stringify(msg));
  log(`${label} for ${t === 'all' ? 'all' : name(Number(t))}: sent`);
}

function undo() {
  if (!ws || ws.readyState !== WebSocket.OPEN) return;
  const t = $('target').value;
  ws.send(JSON.stringify(t === 'all' ? {type: 'undo'} : {type: 'undo', character: Number(t)}));
}

for (const id of ['good', 'bad', 'very_bad']) $(id).addEventListener('click', () => press(id));
$('undo').addEventListener('click', undo);
$('target').addEventListener('change', () => {
  const t = $('target').value;
  select(t === 'all' ? -1 : Number(t));
});
document.addEventListener('keydown', (ev) => {
  if (ev.target instanceof HTMLInputElement || ev.target instanceof HTMLSelectElement ||
      ev.ctrlKey || ev.altKey || ev.metaKey) return;
  const label = {1: 'good', 2: 'bad', 3: 'very_bad'}[ev.key];
  if (label) { ev.preventDefault(); press(label); } else if (ev.key === 'u' || ev.key === 'U') undo();
});
$('mic').addEventListener('click', () => startMic().catch((e) => status('microphone: ' + e.message, true)));
$('file').addEventListener('change', (ev) => {
  const f = ev.target.files[0];
  if (f) playFile(f).catch((e) => status(`cannot play ${f.name}: ${e.message}`, true));
});
$('stop').addEventListener('click', () => {
  stopSource();
  if (ws) ws.send(JSON.stringify({type: 'stop'}));
});
$('room').addEventListener('click', (ev) => {
  if (!room) return;
  const i = room.pick(ev.clientX, ev.clientY);
  select(i === state.selected ? -1 : i);
});
$('room').addEventListener('mousemove', (ev) => {
  const tip = $('tip');
  const i = room ? room.pick(ev.clientX, ev.clientY) : -1;
  if (i < 0) { tip.style.display = 'none'; return; }
  const d = describe(i), rect = $('room').getBoundingClientRect();
  const f = latest[i];
  tip.textContent = `${name(i)} (seed ${state.headers[i].seed}): ${d.doing}` +
    `${f ? ` (edge ${f.edge})` : ''}; voice ${d.voice}`;
  tip.style.left = `${ev.clientX - rect.left + 12}px`;
  tip.style.top = `${ev.clientY - rect.top + 12}px`;
  tip.style.display = 'block';
});
$('room').addEventListener('mouseleave', () => { $('tip').style.display = 'none'; });

// ------------------------------------------------------------------ drawing
let lastText = 0;
function loop(now) {
  if (room) {
    let any = false;
    for (let i = 0; i < N; i++) {
      const f = latest[i];
      if (f && f.index !== shown[i]) { room.render(i, f); shown[i] = f.index; any = true; }
    }
    if (any) { room.draw(); state.rendered++; }
  }
  if (now - lastText > 250) {
    lastText = now;
    const rows = $('cast').tBodies[0].rows;
    for (const tr of rows) {
      const d = describe(Number(tr.dataset.character));
      tr.querySelector('.doing').textContent = d.doing;
      tr.querySelector('.doing').className = d.nod ? 'doing nod' : 'doing';
      tr.querySelector('.voice').textContent = d.voice;
    }
    const total = state.frames.reduce((a, b) => a + b, 0);
    $('frames').textContent = `${total} (${N} characters)`;
    const L = state.latencyMs.slice(-100).sort((a, b) => a - b);
    $('latency').textContent = L.length
      ? `${L[Math.floor(0.5 * L.length)].toFixed(0)} ms median (audio sent to frames received)` : '-';
    if (state.capture) {
      $('audio').textContent = `${state.capture}, ${sampleRate ?? '?'} Hz, ` +
        `${(state.samplesSent / (sampleRate || 1)).toFixed(1)} s sent`;
    }
  }
  requestAnimationFrame(loop);
}
requestAnimationFrame(loop);

async function poll() {
  try {
    const h = await (await fetch('/healthz?window=5')).json();
    state.health = h;
    const l = h.latency || {};
    const per = l.p50_ms !== undefined ? `${l.p50_ms.toFixed(1)} ms p50, ${l.p99_ms.toFixed(1)} ms p99 per block; ` : '';
    $('server').textContent = `${per}${h.sessions} session(s)`;
    if (!$('title').dataset.set) {
      $('title').dataset.set = '1';
      const models = (h.models || []).map((m) => m.name).join(', ');
      $('title').textContent = `an audience of ${N}: ${models || h.model}` +
        (h.origin ? ` (${h.origin.split(':')[0]})` : '');
    }
  } catch (_) {
    $('server').textContent = 'unreachable';
  }
}
poll();
setInterval(poll, 2000);
if (params.get('autostart') === 'mic') $('mic').click();
