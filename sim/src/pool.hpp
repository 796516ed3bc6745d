#pragma once
// A persistent pool of worker threads for the vectorised environment: run(fn) calls fn(w) for every
// worker w in [0, size()) (w = 0 on the calling thread) and returns when all are done. Keeping the
// threads alive avoids a thread start per policy step (parallel_for of formats/batch.hpp starts
// them per call).

#include <condition_variable>
#include <cstdint>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace h3d::sim {

class WorkerPool {
 public:
  explicit WorkerPool(int threads);
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  int size() const { return static_cast<int>(threads_.size()) + 1; }
  /// @brief fn(w) on every worker; the first exception thrown is rethrown here.
  void run(const std::function<void(int)>& fn);

 private:
  void loop(int w);

  std::mutex mu_;
  std::condition_variable start_cv_, done_cv_;
  const std::function<void(int)>* job_ = nullptr;
  std::uint64_t generation_ = 0;
  int pending_ = 0;
  bool stop_ = false;
  std::exception_ptr error_;
  std::vector<std::thread> threads_;
};

}  // namespace h3d::sim
