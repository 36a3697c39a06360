#include "engine/parallel.h"

#include <omp.h>

#include "engine/check.h"

namespace p3d {

void set_num_threads(int n) {
    P3D_CHECK(n >= 1, "thread count must be >= 1, got ", n);
    omp_set_num_threads(n);
}
int num_threads() { return omp_get_max_threads(); }
bool run_serial() { return omp_get_max_threads() == 1 || omp_in_parallel(); }
int thread_index() { return omp_get_thread_num(); }

}  // namespace p3d
