// Stub: replaced by the engine.
#include "granular/engine.hpp"
namespace granular {
class EngineCore { public: virtual ~EngineCore() = default; };
Engine::Engine(const Scene&) { throw std::runtime_error("engine not implemented yet"); }
Engine::Engine(const Scene&, const std::vector<GrainState>&) { throw std::runtime_error("engine not implemented yet"); }
Engine::Engine(std::unique_ptr<EngineCore> core) : core_(std::move(core)) {}
Engine::~Engine() = default;
Engine::Engine(Engine&&) noexcept = default;
Engine& Engine::operator=(Engine&&) noexcept = default;
const Scene& Engine::scene() const { throw 1; }
void Engine::attach(Observer*) {}
void Engine::detach_all() {}
void Engine::set_sample_interval(double) {}
RunResult Engine::run(const RunLimits&) { return {}; }
double Engine::time() const { return 0; }
std::size_t Engine::grains() const { return 0; }
const Counters& Engine::counters() const { static Counters c; return c; }
Snapshot Engine::snapshot() const { return {}; }
double Engine::kinetic_energy() const { return 0; }
Vec2 Engine::momentum() const { return {}; }
double Engine::packing_fraction() const { return 0; }
std::uint64_t Engine::state_hash() const { return 0; }
void Engine::write_checkpoint(const std::string&) const {}
Engine Engine::from_checkpoint(const std::string&) { throw std::runtime_error("no"); }
}  // namespace granular
