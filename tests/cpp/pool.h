// A parallel-for over std::threads for the C++ test programs: what an engine's job system does
// with a batch job's parts (ParallelFor, a thread pool).
#pragma once

#include <atomic>
#include <cstdint>
#include <thread>
#include <vector>

namespace test {

/// Calls `run(i)` for every i in [0, parts) on `workers` threads, each taking the next index,
/// and returns when all have returned.
template <class Run>
void parallel_for(uint32_t parts, const Run &run, int workers = 3) {
    std::atomic<uint32_t> next{0};
    std::vector<std::thread> threads;
    for (int w = 0; w < workers; w++)
        threads.emplace_back([&] {
            for (uint32_t i = next++; i < parts; i = next++) run(i);
        });
    for (std::thread &t : threads) t.join();
}

} // namespace test
