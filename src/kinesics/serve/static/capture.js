// Audio capture for the pages of `kinesics serve`: the microphone, lossless through
// MediaStreamTrackProcessor where the browser has it (DESIGN.md: in headless Chromium it
// delivered every sample of a fake-microphone WAV), else through an AudioWorklet (which may
// insert or drop 10 ms blocks). Mono float32 blocks go to onSamples(samples, sampleRate).

/** The AudioWorklet that mixes the microphone to mono and posts 1024-sample blocks. */
export const TAP = `class KinesicsTap extends AudioWorkletProcessor {
  constructor() { super(); this.buf = new Float32Array(1024); this.n = 0; }
  process(inputs) {
    const inp = inputs[0];
    if (!inp || !inp.length) return true;
    const ch = inp.length, m = inp[0].length;
    for (let i = 0; i < m; i++) {
      let s = 0;
      for (let c = 0; c < ch; c++) s += inp[c][i];
      this.buf[this.n++] = s / ch;
      if (this.n === this.buf.length) { this.port.postMessage(this.buf.slice(0)); this.n = 0; }
    }
    return true;
  }
}
registerProcessor('kinesics-tap', KinesicsTap);`;

/** Start the microphone; returns {kind, capture, stop()}. */
export async function captureMic(onSamples, {worklet = false} = {}) {
  const stream = await navigator.mediaDevices.getUserMedia({
    audio: {echoCancellation: false, noiseSuppression: false, autoGainControl: false}});
  const track = stream.getAudioTracks()[0];
  if (typeof MediaStreamTrackProcessor === 'function' && !worklet) {
    const proc = new MediaStreamTrackProcessor({track, maxBufferSize: 200});
    const reader = proc.readable.getReader();
    let stopped = false, buf = null;
    (async () => {
      while (!stopped) {
        const {value: ad, done} = await reader.read();
        if (done || !ad) break;
        try {
          const n = ad.numberOfFrames, ch = ad.numberOfChannels;
          const out = new Float32Array(n);
          if (!buf || buf.length < n) buf = new Float32Array(n);
          for (let c = 0; c < ch; c++) {
            ad.copyTo(buf, {planeIndex: c, format: 'f32-planar'});
            for (let i = 0; i < n; i++) out[i] += buf[i] / ch;
          }
          onSamples(out, ad.sampleRate);
        } finally {
          ad.close();
        }
      }
    })();
    return {kind: 'mic', capture: 'MediaStreamTrackProcessor',
            stop() { stopped = true; reader.cancel().catch(() => {}); track.stop(); }};
  }
  const rate = track.getSettings().sampleRate;
  let ctx;
  try { ctx = new AudioContext(rate ? {sampleRate: rate} : {}); } catch (_) { ctx = new AudioContext(); }
  const url = URL.createObjectURL(new Blob([TAP], {type: 'text/javascript'}));
  await ctx.audioWorklet.addModule(url);
  const node = new AudioWorkletNode(ctx, 'kinesics-tap', {numberOfInputs: 1, numberOfOutputs: 1});
  const mute = ctx.createGain();
  mute.gain.value = 0;
  const src = ctx.createMediaStreamSource(stream);
  src.connect(node); node.connect(mute); mute.connect(ctx.destination);
  node.port.onmessage = (ev) => onSamples(ev.data, ctx.sampleRate);
  await ctx.resume();
  return {kind: 'mic', capture: 'AudioWorklet', stop() {
    node.port.onmessage = null; src.disconnect(); track.stop(); ctx.close();
  }};
}

/** Play an audio file aloud and stream it in real time; returns {kind, capture, stop()}. */
export async function captureFile(file, onSamples, onEnd) {
  const ctx = new AudioContext();
  const buf = await ctx.decodeAudioData(await file.arrayBuffer());
  const rate = buf.sampleRate, n = buf.length, mono = new Float32Array(n);
  for (let c = 0; c < buf.numberOfChannels; c++) {
    const x = buf.getChannelData(c);
    for (let i = 0; i < n; i++) mono[i] += x[i] / buf.numberOfChannels;
  }
  const node = ctx.createBufferSource();
  node.buffer = buf;
  node.connect(ctx.destination);
  await ctx.resume();
  node.start();
  const t0 = performance.now();
  let sent = 0;
  const timer = setInterval(() => {
    const due = Math.min(n, Math.floor(((performance.now() - t0) / 1000) * rate));
    while (sent < due) {
      const end = Math.min(due, sent + rate);
      onSamples(mono.subarray(sent, end), rate);
      sent = end;
    }
    if (sent >= n) { clearInterval(timer); setTimeout(onEnd, 300); }
  }, 20);
  return {kind: 'file', capture: 'file', duration: buf.duration, stop() {
    clearInterval(timer); try { node.stop(); } catch (_) { /* ended */ } ctx.close();
  }};
}
