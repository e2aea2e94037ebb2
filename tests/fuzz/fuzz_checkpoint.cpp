// libFuzzer target: a checkpoint file -> granular::read_checkpoint (the stored
// scene validated, every index checked, the heap rebuilt) and a few
// collisions of the restored run. Inputs: edit scripts on small checkpoints (h5_mutate.hpp).
#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz_common.hpp"
#include "granular/checkpoint.hpp"
#include "granular/engine.hpp"

namespace {
const std::string kPath = granular::fuzz::input_path("checkpoint.h5");
}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  granular::fuzz::quiet_hdf5();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (!granular::fuzz::prepare_file(kPath, data, size)) return 0;
  granular::fuzz::refusals_only([&] {
    granular::Engine engine = granular::read_checkpoint(kPath);
    granular::RunLimits limits;
    limits.collisions = 50;
    limits.events = 5000;  // bounded work per input, whatever the restored state
    (void)engine.run(limits);
  });
  return 0;
}
