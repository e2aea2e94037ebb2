// granular estimators — everything a user of the estimators library includes.
#pragma once

#include "granular/estimators/blocking.hpp"
#include "granular/estimators/configs.hpp"
#include "granular/estimators/estimator.hpp"
#include "granular/estimators/event_log.hpp"
#include "granular/estimators/grid.hpp"
#include "granular/estimators/kinematics.hpp"
#include "granular/estimators/named_array.hpp"
#include "granular/estimators/sums.hpp"
