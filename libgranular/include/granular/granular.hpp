// granular — the public API in one include: scenes, the engine, observers,
// the event records they receive, and event streams (record / replay).
#pragma once

#include "granular/compress.hpp"
#include "granular/engine.hpp"
#include "granular/events.hpp"
#include "granular/observer.hpp"
#include "granular/scene.hpp"
#include "granular/stream.hpp"
#include "granular/vec.hpp"
#include "granular/version.hpp"
