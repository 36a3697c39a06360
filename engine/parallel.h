#pragma once
// Threading: the only place OpenMP appears. Work is split statically over an index range, each
// index is computed by exactly one thread with a fixed operation order, so results are
// bit-identical for any thread count. Never nested: a parallel_for inside another runs serially.
#include <cstdint>

namespace p3d {

void set_num_threads(int n);  // n >= 1
// Counts set_num_threads calls on the calling thread: a change may bring new OpenMP workers
// (with empty thread-local scratch), so per-worker warm-ups key on it.
int thread_setting_epoch();
int num_threads();
// True when a parallel region would run on one thread (1 thread configured, or already inside a
// region): the loops below then run inline, because libgomp heap-allocates a team for every
// one-thread region (a per-frame allocation otherwise).
bool run_serial();

// fn(i) for i in [0, n).
template <class F>
void parallel_for(int64_t n, F&& fn) {
    if (run_serial()) {
        for (int64_t i = 0; i < n; ++i) fn(i);
        return;
    }
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < n; ++i) fn(i);
}

// fn(i) with dynamic scheduling: for uneven work items. Still deterministic, because an item's
// result never depends on which thread runs it.
template <class F>
void parallel_for_dynamic(int64_t n, F&& fn) {
    if (run_serial()) {
        for (int64_t i = 0; i < n; ++i) fn(i);
        return;
    }
#pragma omp parallel for schedule(dynamic, 1)
    for (int64_t i = 0; i < n; ++i) fn(i);
}

// fn(begin, end) over contiguous chunks of at least `grain` indices.
template <class F>
void parallel_for_range(int64_t n, int64_t grain, F&& fn) {
    if (grain < 1) grain = 1;
    int64_t chunks = (n + grain - 1) / grain;
    if (run_serial()) {
        for (int64_t c = 0; c < chunks; ++c) fn(c * grain, c * grain + grain < n ? c * grain + grain : n);
        return;
    }
#pragma omp parallel for schedule(static)
    for (int64_t c = 0; c < chunks; ++c) {
        int64_t b = c * grain, e = b + grain < n ? b + grain : n;
        fn(b, e);
    }
}

// Index of the calling thread inside a parallel region (0 outside), for per-thread scratch.
int thread_index();

}  // namespace p3d
