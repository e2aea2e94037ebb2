#include <gtest/gtest.h>
#include "granular/scene.hpp"
TEST(Scene, Placeholder) { EXPECT_THROW(granular::load_scene("/nonexistent.toml"), granular::SceneError); }
