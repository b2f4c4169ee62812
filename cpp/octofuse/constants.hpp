// Numbers of OctoMap's that octofuse relies on, written once.
#pragma once

namespace octofuse {

/// OctoMap's default inverse sensor model and filter bounds (OcTree's constructor).
constexpr double kDefaultProbHit = 0.7;
constexpr double kDefaultProbMiss = 0.4;
constexpr double kDefaultClampMin = 0.1192;
constexpr double kDefaultClampMax = 0.971;
constexpr double kDefaultOccupancyThreshold = 0.5;

/// OcTreeKey of coordinate 0: keys are 16-bit, centred on the origin (tree_max_val).
constexpr int kKeyOffset = 32768;

/// A pose's rotation block R is accepted when ||R^T R - I|| (Frobenius) is at most this:
/// tracking systems and text files with 6-8 digits give ~1e-4, float32 storage ~1e-7.
constexpr double kRotationTolerance = 1e-3;
/// Below this deviation a rotation is used exactly as given (re-orthonormalising it would
/// only move its last bits); above it, it is replaced by the nearest rotation.
constexpr double kRotationExact = 1e-9;

}  // namespace octofuse
