// libFuzzer target: an event stream file -> StreamReader: open (every object
// the format needs), info, verify (every row, checksums, order), the initial
// state, the first rows, and a short replay into an observer.
// Inputs: edit scripts on small recorded streams (h5_mutate.hpp; run-tests.sh records them).
#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz_common.hpp"
#include "granular/observer.hpp"
#include "granular/stream.hpp"

namespace {

// Wants every kind, does nothing with them: replay runs its full dispatch.
class Sink final : public granular::Observer {
 public:
  std::uint32_t wants() const override { return ~0u; }
};

const std::string kPath = granular::fuzz::input_path("stream.h5");

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  granular::fuzz::quiet_hdf5();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (!granular::fuzz::prepare_file(kPath, data, size)) return 0;
  granular::fuzz::refusals_only([&] {
    granular::StreamReader reader(kPath);
    (void)reader.info();
    (void)reader.verify();
    (void)reader.initial_state();
    (void)reader.read(0, 64);
    Sink sink;
    granular::ReplayOptions options;
    options.range.to_event = 200;  // bounded work per input
    options.sample_interval = 0.0;
    (void)reader.replay({&sink}, options);
  });
  return 0;
}
