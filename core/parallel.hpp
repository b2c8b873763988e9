#pragma once
// parallel_for over an index range on all cores, in contiguous chunks. Used by preprocessing,
// synthesis and the CPU renderer; deterministic as long as the body writes disjoint outputs.
#include <cstdint>
#include <functional>

namespace tvz {

// Number of worker threads used by parallel_for (TVZ_THREADS overrides, else hardware cores).
unsigned thread_count();

// Calls body(begin, end) on disjoint sub-ranges covering [0, n), at least `grain` items each,
// possibly concurrently. Returns after all calls have finished. Exceptions in the body terminate.
void parallel_for(int64_t n, int64_t grain, const std::function<void(int64_t, int64_t)>& body);

}  // namespace tvz
