// granular — the public API in one include: scenes, the engine, observers and
// the event records they receive.
#pragma once

#include "granular/engine.hpp"
#include "granular/events.hpp"
#include "granular/observer.hpp"
#include "granular/scene.hpp"
#include "granular/vec.hpp"
#include "granular/version.hpp"
