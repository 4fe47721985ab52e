// One OpenMP pool per process: why LibTorch work off the inference worker runs on a thread that
// exits.
//
// libgomp (GCC's OpenMP runtime, which Debian's LibTorch and OpenBLAS use) gives every thread
// that runs a parallel region a pool of helper threads of its own, kept until that thread exits.
// While the pools' threads outnumber the process's cores, libgomp cuts the time a waiting thread
// spins before it sleeps from about 3 ms to about 100 iterations (its "throttled" spin count), so
// every helper thread sleeps and is woken at each of the network's several hundred parallel
// regions. Measured here (2 cores, small preset, batch 1): a second pool, kept by the thread that
// loaded the model, made the worker's inference take ~300 voluntary context switches per call
// against ~10 with one pool, and ~10% longer.
//
// So the inference worker's pool must be the only one that stays: code that may run LibTorch
// parallel regions on another thread (loading, initialising or preparing a network) runs
// through RunOnExitingThread, whose pool is released when its thread ends.
#pragma once

#include <optional>
#include <thread>
#include <type_traits>
#include <utility>

namespace mambabev::server {

// Runs `fn` on a new thread, waits for it, and returns its result. `fn` must not throw (an
// exception would end the process, as from any std::thread); return a Status instead.
template <typename Fn>
std::invoke_result_t<Fn> RunOnExitingThread(Fn&& fn) {
  std::optional<std::invoke_result_t<Fn>> result;
  std::thread([&] { result.emplace(std::forward<Fn>(fn)()); }).join();
  return *std::move(result);
}

}  // namespace mambabev::server
