// ONNX Runtime (onnxruntime-node, CPU EP) runner for bench/compare: one case, one JSON line.
// Usage: node run_ort.js DIR DEPTH H W THREADS REPS OUT.f32
const fs = require('fs');
const path = require('path');
const ort = require('onnxruntime-node');

async function main() {
  const [dir, depth, h, w, threads, reps, out] = process.argv.slice(2);
  const H = +h, W = +w;
  const sess = await ort.InferenceSession.create(path.join(dir, `resnet${depth}_${H}x${W}.onnx`), {
    executionProviders: ['cpu'], intraOpNumThreads: +threads, interOpNumThreads: 1,
    graphOptimizationLevel: 'all', executionMode: 'sequential',
  });
  const buf = fs.readFileSync(path.join(dir, `input_${H}x${W}.f32`));
  const x = new ort.Tensor('float32', new Float32Array(buf.buffer, buf.byteOffset, 3 * H * W), [1, 3, H, W]);
  const times = [];
  let y;
  for (let i = 0; i < 2 + +reps; ++i) {
    const t0 = process.hrtime.bigint();
    const r = await sess.run({ x });
    const dt = Number(process.hrtime.bigint() - t0) / 1e6;
    y = r.c5;
    if (i >= 2) times.push(dt);
  }
  fs.writeFileSync(out, Buffer.from(y.data.buffer, y.data.byteOffset, y.data.byteLength));
  times.sort((a, b) => a - b);
  const rss = process.resourceUsage().maxRSS / 1024;  // KiB -> MiB
  console.log(JSON.stringify({ ms: times[Math.floor(times.length / 2)], rss_mb: rss, out_shape: y.dims }));
}
main().catch((e) => { console.error(e); process.exit(1); });
