// granular command — handing out numbered tasks to the processes of an
// ensemble or a sweep: one process, or the ranks of an MPI job.
//
// Under `mpirun -n K granular ensemble|sweep ...` (a build with MPI, see
// docs/scaling.md) every rank takes the next task from one shared counter
// (MPI one-sided fetch-and-add on rank 0), so ranks that draw short tasks take
// more of them: dynamic load balancing with no idle master. Afterwards every
// rank sends the files it produced to rank 0 (gather), which writes any it
// does not see (ranks on machines without a shared file system) and does the
// merging and the outputs. Without MPI, or when not started by mpirun, there is
// one rank and the counter is local.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace granular::cli {

class TaskPool {
 public:
  // Starts MPI when this process was launched by an MPI launcher and the
  // build has MPI; otherwise a single rank.
  TaskPool();
  ~TaskPool();
  TaskPool(const TaskPool&) = delete;
  TaskPool& operator=(const TaskPool&) = delete;

  int rank() const { return rank_; }
  int size() const { return size_; }
  bool mpi() const { return mpi_; }

  // The next task number, in [0, count), or -1 when every task is handed
  // out. Every rank must call it until it returns -1.
  std::int64_t next(std::int64_t count);
  // Waits for every rank (no-op with one rank).
  void barrier();
  // Sends each rank's files (paths, identical on every rank's view of the
  // output directory) to rank 0, which writes those it lacks or that differ.
  // Returns on rank 0 the number of files it wrote. Collective.
  std::size_t gather_files(const std::vector<std::string>& produced);
  // Logical OR over the ranks of `flag` (e.g. "some task failed"). Collective.
  bool any(bool flag);

  // True when this build was compiled with MPI.
  static bool built_with_mpi();

 private:
  int rank_ = 0, size_ = 1;
  bool mpi_ = false;
  std::int64_t local_next_ = 0;
  void* window_ = nullptr;  // MPI_Win (opaque here)
  std::int64_t* counter_ = nullptr;
};

}  // namespace granular::cli
