// ONNX Runtime (onnxruntime-node, CPU EP) runner of bench/compare/dino.sh: one DINO case, one JSON line.
// Usage: node run_ort_dino.js MODEL.onnx INPUT.f32 H W THREADS REPS WARMUP OUT_PREFIX
// Writes OUT_PREFIX_{logits,boxes,scores}.f32 and OUT_PREFIX_topk.i32 (the model's outputs, see
// dino_export.py) of the last run.
const fs = require('fs');
const ort = require('onnxruntime-node');

async function main() {
  const [model, input, h, w, threads, reps, warmup, out] = process.argv.slice(2);
  const H = +h, W = +w;
  const t0 = process.hrtime.bigint();
  const sess = await ort.InferenceSession.create(model, {
    executionProviders: ['cpu'], intraOpNumThreads: +threads, interOpNumThreads: 1,
    graphOptimizationLevel: 'all', executionMode: 'sequential',
  });
  const load_ms = Number(process.hrtime.bigint() - t0) / 1e6;
  const buf = fs.readFileSync(input);
  const x = new ort.Tensor('float32', new Float32Array(buf.buffer, buf.byteOffset, 3 * H * W), [1, 3, H, W]);
  const times = [];
  let r;
  for (let i = 0; i < +warmup + +reps; ++i) {
    const t = process.hrtime.bigint();
    r = await sess.run({ x });
    const dt = Number(process.hrtime.bigint() - t) / 1e6;
    if (i >= +warmup) times.push(dt);
  }
  for (const k of ['logits', 'boxes', 'scores']) {
    const d = r[k].data;
    fs.writeFileSync(`${out}_${k}.f32`, Buffer.from(d.buffer, d.byteOffset, d.byteLength));
  }
  const topk = Int32Array.from(r.topk.data, (v) => Number(v));
  fs.writeFileSync(`${out}_topk.i32`, Buffer.from(topk.buffer));
  times.sort((a, b) => a - b);
  const rss = process.resourceUsage().maxRSS / 1024;  // KiB -> MiB
  console.log(JSON.stringify({ ms: times[Math.floor(times.length / 2)], times_ms: times, rss_mb: rss,
                               load_ms, ort: require('onnxruntime-node/package.json').version }));
}
main().catch((e) => { console.error(e); process.exit(1); });
