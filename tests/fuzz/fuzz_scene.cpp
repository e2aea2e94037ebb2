// libFuzzer target: scene text (TOML) -> parse_scene (syntax, keys, types,
// validation). Seeds: data/scenes/*.toml.
#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz_common.hpp"
#include "granular/scene.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  granular::fuzz::refusals_only([&] {
    const granular::Scene s = granular::parse_scene(text, "fuzz.toml");
    // A scene that parses also goes through the --scene-set path (parse, edit, print, parse).
    (void)granular::set_scene_keys(s, {"scene.name=fuzz"});
  });
  return 0;
}
