// The one place that turns a ModelSpec (kernel.py model_arrays) into a Pinocchio model: shared by
// engine.cpp (the trial loops) and linearise.cpp (the trial's linearisation). Pinocchio header only.
#pragma once

#include <pinocchio/multibody.hpp>

#include "engine.hpp"

namespace pdtilc {

pinocchio::Model build_model(const ModelSpec& s);

}  // namespace pdtilc
