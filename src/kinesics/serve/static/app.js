// The live page of `kinesics serve`: one WebSocket session (docs/protocol.md), audio from the
// microphone or from a file, the character and the strip chart (viewer.js), feedback buttons.
import * as THREE from './vendor/three/three.module.min.js';
import {Figure, StripChart, decodeFrame, edgeKind, formatFps} from './viewer.js';
import {TAP} from './capture.js';

const $ = (id) => document.getElementById(id);
const config = JSON.parse($('config').textContent || '{}');
const params = new URLSearchParams(location.search);
const KEEP = 36000;
const keepAudio = params.get('debug') === 'audio'; // keep the captured samples (to check them) // feature history kept for inspection (20 min at 30 fps)

// Everything a test (or a curious user in the console) may want to read.
const state = window.kinesics = {
  config, header: null, session: null, source: null, capture: null,
  frames: 0, firstIndex: -1, lastIndex: -1, dropped: 0, shown: -1, rendered: 0,
  pitch: [], intensity: [], combination: [], index: [],
  latencyMs: [], timestampJumps: 0, jumpLog: [], samplesSent: 0, sampleRate: null,
  events: [], acks: [], undone: [], errors: [], ended: null, values: 0, keptAudio: [],
};

let figure = null, chart = null, latest = null, session = null, source = null;
let pressId = 0;

function status(text, err = false) {
  $('status').textContent = text;
  $('status').className = err ? 'sub err' : 'sub';
}

function logLine(text, cls = '', key = null) {
  const li = document.createElement('li');
  li.textContent = text;
  if (cls) li.className = cls;
  if (key !== null) li.dataset.key = String(key);
  $('log').prepend(li);
  return li;
}

function setButtons(on) {
  for (const id of ['good', 'bad', 'very_bad', 'undo']) $(id).disabled = !on;
  $('stop').disabled = !(on || source);
}

function pct(xs, p) {
  if (!xs.length) return NaN;
  const s = xs.slice().sort((a, b) => a - b);
  return s[Math.min(s.length - 1, Math.floor(p * s.length))];
}

// ------------------------------------------------------------------ the session
class Session {
  constructor(start) {
    this.start = start;
    this.sent = []; // [end time (s) of the audio sent so far, performance.now() of sending]
    this.sentSamples = 0;
    this.pending = [];
    this.begun = false;
    this.closed = false;
    // the server's per-run token (when it has one) came in the page's URL: pass it on
    const token = params.get('token');
    const url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/ws` +
      (token ? `?token=${encodeURIComponent(token)}` : '');
    this.ws = new WebSocket(url);
    this.ws.binaryType = 'arraybuffer';
    this.opened = new Promise((resolve, reject) => {
      this.ws.onopen = () => resolve();
      this.ws.onerror = () => reject(new Error('cannot connect to ' + url));
    });
    this.ws.onmessage = (ev) => this.receive(ev.data);
    this.ws.onclose = (ev) => this.onclose(ev);
    this.opened.then(() => {
      if (start) this.begin(start);
    }, (err) => status(err.message, true));
  }

  begin(start) {
    if (this.begun) return;
    this.start = start;
    this.ws.send(JSON.stringify({type: 'start', protocol: 1, ...start}));
    this.begun = true;
    for (const block of this.pending) this._send(block);
    this.pending = [];
  }

  /** Float32 mono samples at start.sample_rate (queued until the start message is sent). */
  audio(samples) {
    if (this.closed) return;
    if (!this.begun) {
      this.pending.push(samples.slice());
      return;
    }
    this._send(samples);
  }

  _send(samples) {
    this.ws.send(samples);
    this.sentSamples += samples.length;
    state.samplesSent = this.sentSamples;
    this.sent.push([this.sentSamples / this.start.sample_rate, performance.now()]);
  }

  control(msg) {
    if (this.ws.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify(msg));
  }

  stop() {
    this.control({type: 'stop'});
    this.closed = true;
  }

  receive(data) {
    if (typeof data === 'string') {
      this.event(JSON.parse(data));
      return;
    }
    const f = decodeFrame(data);
    const t = performance.now();
    // latency: from sending the audio that reached this frame's time to receiving the frame
    while (this.sent.length > 1 && this.sent[0][0] < f.time - 1e-9) this.sent.shift();
    if (this.sent.length && this.sent[0][0] >= f.time - 1e-9) {
      state.latencyMs.push(t - this.sent[0][1]);
      if (state.latencyMs.length > 300) state.latencyMs.shift();
    }
    if (state.lastIndex >= 0 && f.index !== state.lastIndex + 1) {
      state.dropped += Math.max(0, f.index - state.lastIndex - 1);
    }
    if (state.firstIndex < 0) state.firstIndex = f.index;
    state.lastIndex = f.index;
    state.frames++;
    const v = chart.push(f);
    for (const [arr, x] of [[state.pitch, v.pitch], [state.intensity, v.intensity],
                            [state.combination, f.combination], [state.index, f.index]]) {
      arr.push(x);
      if (arr.length > KEEP) arr.shift();
    }
    latest = f;
  }

  event(ev) {
    state.events.push(ev);
    if (state.events.length > 1000) state.events.shift();
    switch (ev.type) {
      case 'header': onHeader(ev); break;
      case 'decision':
        $('edge').title = `p=${Number(ev.probability).toFixed(2)}, values v${ev.values_version}`;
        break;
      case 'ack': {
        state.acks.push(ev);
        const li = document.querySelector(`#log li[data-key="${ev.id}"]`);
        const a = (ev.attributed || [])[0];
        const what = a ? ` ${a.frames} frames seen (from ${a.first_frame}), combination `
          + `${a.combination}${a.scope === 'everywhere' ? ', everywhere' : ''}` : '';
        const text = `#${ev.press} ${ev.label} at ${Number(ev.time_s).toFixed(2)} s:${what}, logged`;
        if (li) { li.textContent = text; li.dataset.press = ev.press; } else logLine(text);
        break;
      }
      case 'undone': {
        state.undone.push(ev);
        const li = document.querySelector(`#log li[data-press="${ev.press}"]`);
        if (li) li.classList.add('undone');
        logLine(`undo #${ev.press}: logged`);
        break;
      }
      case 'values': {
        state.values = ev.version;
        const ms = Object.values(ev.press_to_values_ms || {});
        $('values').textContent = `version ${ev.version} (solve ${Number(ev.solve_ms).toFixed(0)} ms`
          + (ms.length ? `, press to values ${Number(ms[ms.length - 1]).toFixed(0)} ms)` : ')');
        for (const [pid, rep] of Object.entries(ev.reports || {})) {
          // what each press changed, and what it could not do (dead ends, an empty graph)
          const li = document.querySelector(`#log li[data-press="${pid}"]`);
          const did = `${rep.edges} edges changed` + (rep.forbidden_edges ? `, ${rep.forbidden_edges} forbidden` : '');
          if (li) li.textContent += `; ${did}`;
          for (const note of rep.could_not || []) logLine(`#${pid} could not: ${note}`, 'error');
        }
        break;
      }
      case 'error':
        state.errors.push(ev);
        logLine(`error ${ev.code}: ${ev.message}`, 'error');
        if (ev.fatal) status(`closed: ${ev.code}`, true);
        break;
      case 'end':
        state.ended = ev.reason;
        status(`session ended: ${ev.reason}`);
        break;
      default: break;
    }
  }

  onclose(ev) {
    this.closed = true;
    if (session === this) {
      session = null;
      state.session = null;
      setButtons(false);
      if (!state.ended && ev.code !== 1000) status(`closed (${ev.code}) ${ev.reason || ''}`, true);
      stopSource();
    }
  }
}

function onHeader(h) {
  const same = state.header && JSON.stringify(state.header.skeleton) === JSON.stringify(h.skeleton);
  state.header = h;
  if (!same || !figure) {
    if (figure) figure.dispose();
    figure = new Figure(THREE, $('figure'), h);
  }
  chart = new StripChart($('chart'), h);
  state.renderer = figure.mode;
  state.figure = figure;
  status(`${h.mode} session ${h.session} · ${formatFps(h.fps)} fps · policy ${h.policy}`);
  setButtons(true);
}

function openSession(start) {
  closeSession();
  Object.assign(state, {frames: 0, firstIndex: -1, lastIndex: -1, dropped: 0, ended: null,
                        latencyMs: [], timestampJumps: 0, jumpLog: [], samplesSent: 0,
                        shown: -1, pitch: [], intensity: [], combination: [], index: [],
                        keptAudio: []});
  latest = null;
  session = new Session(start);
  state.session = session;
  status('connecting');
  $('stop').disabled = false;
  return session;
}

function closeSession() {
  if (session) { session.stop(); session = null; state.session = null; }
}

function stopSource() {
  if (source) { const s = source; source = null; state.source = null; s.stop(); }
  $('stop').disabled = !session;
}

// ------------------------------------------------------------------ audio sources
async function startMic() {
  stopSource();
  const stream = await navigator.mediaDevices.getUserMedia({
    audio: {echoCancellation: false, noiseSuppression: false, autoGainControl: false}});
  const track = stream.getAudioTracks()[0];
  const how = params.get('capture');
  const lossless = typeof MediaStreamTrackProcessor === 'function' && how !== 'worklet';
  const s = openSession(null);
  state.capture = lossless ? 'MediaStreamTrackProcessor' : 'AudioWorklet';
  if (lossless) micViaProcessor(s, stream, track);
  else await micViaWorklet(s, stream, track);
  status('microphone: ' + state.capture);
}

function micViaProcessor(s, stream, track) {
  // lossless in Chromium: every sample the track delivers. Its time stamps are only watched:
  // the fake microphone's jump by 10-40 ms now and then while no sample is missing.
  const proc = new MediaStreamTrackProcessor({track, maxBufferSize: 200});
  const reader = proc.readable.getReader();
  let stopped = false, nextTs = null, buf = null;
  source = state.source = {kind: 'mic', stop() {
    stopped = true; reader.cancel().catch(() => {}); track.stop(); s.stop();
  }};
  (async () => {
    while (!stopped) {
      const {value: ad, done} = await reader.read();
      if (done || !ad) break;
      try {
        const n = ad.numberOfFrames, ch = ad.numberOfChannels, rate = ad.sampleRate;
        if (!s.start) {
          state.sampleRate = rate;
          s.start = {sample_rate: rate, channels: 1, format: 'float32'};
          s.opened.then(() => s.begin(s.start));
        }
        if (nextTs !== null && Math.abs(ad.timestamp - nextTs) > 0.5 * (n / rate) * 1e6) {
          state.timestampJumps++;
          state.jumpLog = state.jumpLog.slice(-20);
          state.jumpLog.push({at_s: s.sentSamples / rate, gap_ms: (ad.timestamp - nextTs) / 1000});
        }
        nextTs = ad.timestamp + (n / rate) * 1e6;
        const out = new Float32Array(n);
        if (!buf || buf.length < n) buf = new Float32Array(n);
        for (let c = 0; c < ch; c++) {
          ad.copyTo(buf, {planeIndex: c, format: 'f32-planar'});
          for (let i = 0; i < n; i++) out[i] += buf[i] / ch;
        }
        s.audio(out);
        if (keepAudio) state.keptAudio.push(out);
      } finally {
        ad.close();
      }
    }
  })().catch((err) => status('microphone: ' + err.message, true));
}

async function micViaWorklet(s, stream, track) {
  // the fallback: may insert or drop 10 ms blocks (docs: DESIGN.md, live audio in a browser)
  let ctx;
  const rate = track.getSettings().sampleRate;
  try { ctx = new AudioContext(rate ? {sampleRate: rate} : {}); } catch (_) { ctx = new AudioContext(); }
  const url = URL.createObjectURL(new Blob([TAP], {type: 'text/javascript'}));
  await ctx.audioWorklet.addModule(url);
  const node = new AudioWorkletNode(ctx, 'kinesics-tap', {numberOfInputs: 1, numberOfOutputs: 1});
  const mute = ctx.createGain();
  mute.gain.value = 0;
  const src = ctx.createMediaStreamSource(stream);
  src.connect(node); node.connect(mute); mute.connect(ctx.destination);
  state.sampleRate = ctx.sampleRate;
  s.start = {sample_rate: ctx.sampleRate, channels: 1, format: 'float32'};
  s.opened.then(() => s.begin(s.start));
  node.port.onmessage = (ev) => s.audio(ev.data);
  await ctx.resume();
  source = state.source = {kind: 'mic', stop() {
    node.port.onmessage = null; src.disconnect(); track.stop(); ctx.close(); s.stop();
  }};
}

async function playFile(file) {
  stopSource();
  status(`decoding ${file.name}`);
  const ctx = new AudioContext();
  const buf = await ctx.decodeAudioData(await file.arrayBuffer());
  const rate = buf.sampleRate, n = buf.length, mono = new Float32Array(n);
  for (let c = 0; c < buf.numberOfChannels; c++) {
    const x = buf.getChannelData(c);
    for (let i = 0; i < n; i++) mono[i] += x[i] / buf.numberOfChannels;
  }
  state.sampleRate = rate;
  state.capture = 'file';
  const s = openSession({sample_rate: rate, channels: 1, format: 'float32'});
  await s.opened;
  const node = ctx.createBufferSource();
  node.buffer = buf;
  node.connect(ctx.destination);
  await ctx.resume();
  node.start();
  const t0 = performance.now();
  let sent = 0, timer = null;
  const pump = () => {
    const due = Math.min(n, Math.floor(((performance.now() - t0) / 1000) * rate));
    while (sent < due) {
      const end = Math.min(due, sent + rate);
      s.audio(mono.subarray(sent, end));
      sent = end;
    }
    if (sent >= n) { clearInterval(timer); setTimeout(() => s.stop(), 300); }
  };
  timer = setInterval(pump, 20);
  source = state.source = {kind: 'file', stop() {
    clearInterval(timer); try { node.stop(); } catch (_) { /* ended */ } ctx.close(); s.stop();
  }};
  status(`playing ${file.name} (${buf.duration.toFixed(1)} s at ${rate} Hz)`);
}

// ------------------------------------------------------------------ feedback
function press(label, everywhere = $('everywhere').checked) {
  // a press rates the motion on screen a reaction time ago, in the voice context of then
  // (scope "context") or in every context ("everywhere": very bad = never play this motion)
  if (!session || !state.header) return;
  const id = ++pressId;
  const frame = state.shown >= 0 ? state.shown : undefined;
  const scope = everywhere ? 'everywhere' : 'context';
  session.control({type: 'press', label, frame, id, scope});
  if (chart && latest) chart.mark(latest.time, label);
  logLine(`${label}${everywhere ? ' (everywhere)' : ''} at frame ${frame ?? '?'}: sent`, '', id);
}

function undo() {
  if (!session) return;
  session.control({type: 'undo', id: `u${++pressId}`});
}

for (const id of ['good', 'bad', 'very_bad']) {
  $(id).addEventListener('click', () => press(id));
}
$('undo').addEventListener('click', undo);
document.addEventListener('keydown', (ev) => {
  if (ev.target instanceof HTMLInputElement || ev.ctrlKey && ev.key !== 'z' || ev.altKey || ev.metaKey) return;
  // Shift+1/2/3 arrive as !, @, # (or the layout's own): ev.code names the key itself
  const digit = /^Digit[123]$/.test(ev.code) ? ev.code.slice(5) : ev.key;
  const label = {1: 'good', 2: 'bad', 3: 'very_bad'}[digit];
  if (label) { ev.preventDefault(); press(label, ev.shiftKey || $('everywhere').checked); } else if (ev.key === 'u' || ev.key === 'U' || (ev.ctrlKey && ev.key === 'z')) {
    ev.preventDefault(); undo();
  }
});
$('mic').addEventListener('click', () => startMic().catch((err) => status('microphone: ' + err.message, true)));
$('file').addEventListener('change', (ev) => {
  const f = ev.target.files[0];
  if (f) playFile(f).catch((err) => status(`cannot play ${f.name}: ${err.message}`, true));
});
$('watch').addEventListener('click', () => {
  stopSource();
  state.capture = 'watch';
  openSession({mode: 'watch'});
});
$('stop').addEventListener('click', () => { stopSource(); closeSession(); $('stop').disabled = true; });

// ------------------------------------------------------------------ drawing and readouts
let lastText = 0;
function frameLoop(now) {
  if (latest && figure && latest.index !== state.shown) {
    figure.render(latest);
    chart.draw();
    state.shown = latest.index;
    state.rendered++;
    $('edge').textContent = `${edgeKind(latest)} (edge ${latest.edge})`;
    $('edge').className = edgeKind(latest);
  }
  if (now - lastText > 250) {
    lastText = now;
    const L = state.latencyMs.slice(-100);
    $('latency').textContent = L.length
      ? `${pct(L, 0.5).toFixed(0)} ms median, ${pct(L, 0.95).toFixed(0)} ms p95 (audio sent to frame received)`
      : '-';
    $('dropped').textContent = `${state.dropped} frames of ${state.frames + state.dropped}`;
    $('frame').textContent = state.shown >= 0 ? `${state.shown} (${(state.shown / state.header.fps).toFixed(2)} s)` : '-';
    if (state.capture) {
      $('audio').textContent = state.capture === 'watch' ? 'the server plays its file'
        : `${state.capture}, ${state.sampleRate ?? '?'} Hz, ${(state.samplesSent / (state.sampleRate || 1)).toFixed(1)} s sent`
          + (state.timestampJumps ? `, time stamps jumped ×${state.timestampJumps}` : '');
    }
  }
  requestAnimationFrame(frameLoop);
}
requestAnimationFrame(frameLoop);

async function poll() {
  try {
    const r = await fetch('/healthz?window=5');
    const h = await r.json();
    if (!state.health) $('model').textContent = `${(h.model || '').split('/').pop()} at ${formatFps(h.fps)} fps`;
    state.health = h;
    const l = h.latency || {};
    $('server').textContent = l.p50_ms !== undefined
      ? `${l.p50_ms.toFixed(1)} ms p50, ${l.p99_ms.toFixed(1)} ms p99 per block; ${h.sessions} session(s)`
      : `${h.sessions} session(s)`;
  } catch (_) {
    $('server').textContent = 'unreachable';
  }
}
poll();
setInterval(poll, 2000);
if (config.play) $('watch').title += ': ' + config.play;
else $('watch').disabled = true;
if (params.get('autostart') === 'mic') $('mic').click();
if (params.get('autostart') === 'watch' && config.play) $('watch').click();
