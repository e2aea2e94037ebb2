// placeholder (issues 5/6, being written).
#include <gtest/gtest.h>
