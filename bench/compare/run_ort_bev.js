// ONNX Runtime (onnxruntime-node, CPU EP) runner of bench/compare/bev.sh: every part of
// DIR/parts.json (bev_export.py) on the reference chain's inputs DIR/ref_<name>.f32; one JSON line.
// Usage: node run_ort_bev.js DIR THREADS REPS WARMUP OUT_PREFIX
// Per part: session load ms, median ms of REPS runs after WARMUP, outputs of the last run written to
// OUT_PREFIX_<name>.f32. One session at a time (released before the next part's is created).
const fs = require('fs');
const path = require('path');
const ort = require('onnxruntime-node');

function readF32(file, n) {
  const b = fs.readFileSync(file);
  if (b.length !== 4 * n) throw new Error(`${file}: ${b.length} bytes, expected ${4 * n}`);
  return new Float32Array(b.buffer, b.byteOffset, n);
}

async function main() {
  const [dir, threads, reps, warmup, out] = process.argv.slice(2);
  const man = JSON.parse(fs.readFileSync(path.join(dir, 'parts.json')));
  const parts = {};
  for (const [name, p] of Object.entries(man.parts)) {
    const t0 = process.hrtime.bigint();
    const sess = await ort.InferenceSession.create(p.onnx, {
      executionProviders: ['cpu'], intraOpNumThreads: +threads, interOpNumThreads: 1,
      graphOptimizationLevel: 'all', executionMode: 'sequential',
    });
    const load_ms = Number(process.hrtime.bigint() - t0) / 1e6;
    const feeds = {};
    for (const [n, shape] of p.inputs) {
      feeds[n] = new ort.Tensor('float32', readF32(path.join(dir, `ref_${n}.f32`), shape.reduce((a, b) => a * b, 1)),
                                shape);
    }
    const times = [];
    let r;
    for (let i = 0; i < +warmup + +reps; ++i) {
      const t = process.hrtime.bigint();
      r = await sess.run(feeds);
      const dt = Number(process.hrtime.bigint() - t) / 1e6;
      if (i >= +warmup) times.push(dt);
    }
    for (const [n] of p.outputs) {
      const d = r[n].data;
      fs.writeFileSync(`${out}_${n}.f32`, Buffer.from(d.buffer, d.byteOffset, d.byteLength));
    }
    times.sort((a, b) => a - b);
    parts[name] = { ms: times[Math.floor(times.length / 2)], times_ms: times, load_ms,
                    rss_mb: process.resourceUsage().maxRSS / 1024 };
    await sess.release();
  }
  const ms = Object.values(parts).reduce((a, p) => a + p.ms, 0);
  console.log(JSON.stringify({ ms, parts, rss_mb: process.resourceUsage().maxRSS / 1024,
                               ort: require('onnxruntime-node/package.json').version }));
}
main().catch((e) => { console.error(e); process.exit(1); });
