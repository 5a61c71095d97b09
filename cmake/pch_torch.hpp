// Precompiled for the layers on the tensor path (models, losses, train, pipeline, export).
#pragma once
#include <torch/torch.h>
#include "cmake/pch.hpp"
