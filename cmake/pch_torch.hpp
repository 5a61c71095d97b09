// Precompiled for the layers on the tensor path (models, losses, train, pipeline, export).
#pragma once
#include "cmake/pch.hpp"
#include <torch/torch.h>
