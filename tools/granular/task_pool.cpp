// granular command — the task pool of ensembles and sweeps (task_pool.hpp).
#include "task_pool.hpp"

#include <algorithm>
#include <chrono>
#include <thread>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <stdexcept>

#include "granular/atomic_file.hpp"

#ifdef GRANULAR_WITH_MPI
// The C API only: no deprecated C++ bindings (they need libmpi_cxx).
#define OMPI_SKIP_MPICXX 1
#define MPICH_SKIP_MPICXX 1
#include <mpi.h>
#endif

namespace granular::cli {

namespace {

// Launched by mpirun/mpiexec/srun (OpenMPI, MPICH/PMI, PMIx)?
bool launched_by_mpi() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK"}) {
    if (std::getenv(v) != nullptr) return true;
  }
  return false;
}

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return {};
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

}  // namespace

bool TaskPool::built_with_mpi() {
#ifdef GRANULAR_WITH_MPI
  return true;
#else
  return false;
#endif
}

TaskPool::TaskPool() {
#ifdef GRANULAR_WITH_MPI
  if (!launched_by_mpi()) return;
  int provided = 0;
  if (MPI_Init_thread(nullptr, nullptr, MPI_THREAD_SINGLE, &provided) != MPI_SUCCESS) {
    throw std::runtime_error("MPI_Init failed");
  }
  mpi_ = true;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
  MPI_Comm_size(MPI_COMM_WORLD, &size_);
  MPI_Win win;
  MPI_Win_allocate(rank_ == 0 ? static_cast<MPI_Aint>(sizeof(std::int64_t)) : 0, sizeof(std::int64_t), MPI_INFO_NULL,
                   MPI_COMM_WORLD, &counter_, &win);
  if (rank_ == 0) {
    MPI_Win_lock(MPI_LOCK_EXCLUSIVE, 0, 0, win);
    *counter_ = 0;
    MPI_Win_unlock(0, win);
  }
  window_ = new MPI_Win(win);
  MPI_Barrier(MPI_COMM_WORLD);
#endif
}

TaskPool::~TaskPool() {
#ifdef GRANULAR_WITH_MPI
  if (mpi_) {
    // Ranks done early wait here, sleeping, while rank 0 merges: the
    // collective MPI_Win_free and MPI_Finalize would spin.
    barrier();
    auto* win = static_cast<MPI_Win*>(window_);
    MPI_Win_free(win);
    delete win;
    MPI_Finalize();
  }
#endif
}

std::int64_t TaskPool::next(std::int64_t count) {
  std::int64_t task = local_next_;
#ifdef GRANULAR_WITH_MPI
  if (mpi_) {
    const std::int64_t one = 1;
    auto* win = static_cast<MPI_Win*>(window_);
    MPI_Win_lock(MPI_LOCK_SHARED, 0, 0, *win);
    MPI_Fetch_and_op(&one, &task, MPI_INT64_T, 0, 0, MPI_SUM, *win);
    MPI_Win_unlock(0, *win);
  } else {
    ++local_next_;
  }
#else
  ++local_next_;
#endif
  return task < count ? task : -1;
}

void TaskPool::barrier() {
#ifdef GRANULAR_WITH_MPI
  // A non-blocking barrier polled with sleeps: a rank that has finished its
  // tasks must not spin in MPI's progress loop, taking a core from the
  // replicas the other ranks still run (oversubscribed nodes, --jobs).
  if (mpi_) {
    MPI_Request req;
    MPI_Ibarrier(MPI_COMM_WORLD, &req);
    int done = 0;
    while (MPI_Test(&req, &done, MPI_STATUS_IGNORE) == MPI_SUCCESS && done == 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
#endif
}

bool TaskPool::any(bool flag) {
#ifdef GRANULAR_WITH_MPI
  if (mpi_) {
    int in = flag ? 1 : 0, out = 0;
    MPI_Allreduce(&in, &out, 1, MPI_INT, MPI_LOR, MPI_COMM_WORLD);
    return out != 0;
  }
#endif
  return flag;
}

std::size_t TaskPool::gather_files(const std::vector<std::string>& produced) {
  std::size_t written = 0;
#ifdef GRANULAR_WITH_MPI
  if (!mpi_) return 0;
  barrier();  // every rank done: the transfers below do not wait on a running replica
  // Rank r > 0 sends: its file count, then (path, bytes) per file.
  if (rank_ != 0) {
    const long long n = static_cast<long long>(produced.size());
    MPI_Send(&n, 1, MPI_LONG_LONG, 0, 1, MPI_COMM_WORLD);
    for (const std::string& p : produced) {
      const std::string bytes = read_bytes(p);
      const long long sizes[2] = {static_cast<long long>(p.size()), static_cast<long long>(bytes.size())};
      MPI_Send(sizes, 2, MPI_LONG_LONG, 0, 2, MPI_COMM_WORLD);
      MPI_Send(p.data(), static_cast<int>(p.size()), MPI_CHAR, 0, 3, MPI_COMM_WORLD);
      // Files of up to a few GB: in chunks below INT_MAX.
      for (long long off = 0; off < sizes[1]; off += 1LL << 30) {
        const int len = static_cast<int>(std::min<long long>(1LL << 30, sizes[1] - off));
        MPI_Send(bytes.data() + off, len, MPI_CHAR, 0, 4, MPI_COMM_WORLD);
      }
    }
  } else {
    for (int r = 1; r < size_; ++r) {
      long long n = 0;
      MPI_Recv(&n, 1, MPI_LONG_LONG, r, 1, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
      for (long long f = 0; f < n; ++f) {
        long long sizes[2] = {0, 0};
        MPI_Recv(sizes, 2, MPI_LONG_LONG, r, 2, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
        std::string path(static_cast<std::size_t>(sizes[0]), '\0');
        MPI_Recv(path.data(), static_cast<int>(sizes[0]), MPI_CHAR, r, 3, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
        std::string bytes(static_cast<std::size_t>(sizes[1]), '\0');
        for (long long off = 0; off < sizes[1]; off += 1LL << 30) {
          const int len = static_cast<int>(std::min<long long>(1LL << 30, sizes[1] - off));
          MPI_Recv(bytes.data() + off, len, MPI_CHAR, r, 4, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
        }
        // On a shared file system the file is there already, byte for byte.
        if (read_bytes(path) != bytes) {
          replace_file(path, bytes);
          ++written;
        }
      }
    }
  }
#else
  (void)produced;
#endif
  return written;
}

}  // namespace granular::cli
