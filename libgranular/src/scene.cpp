// Stub: replaced by the scene parser.
#include "granular/scene.hpp"
namespace granular {
Scene load_scene(const std::string& path) { throw SceneError(path + ": scene parsing not implemented yet"); }
Scene parse_scene(const std::string&, const std::string& source) { throw SceneError(source + ": not implemented"); }
void validate(const Scene&) {}
std::vector<GrainState> load_initial_state(const Scene& s) { throw SceneError(s.source + ": not implemented"); }
}  // namespace granular
