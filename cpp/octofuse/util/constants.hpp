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

/// Resolutions (metres) the core accepts. OctoMap keeps points in float and squares
/// coordinate differences in float (Vector3::norm): the key range is +-2^15 resolutions, so a
/// ray inside it is at most sqrt(3) * 2^16 resolutions long and its squared length must stay
/// below FLT_MAX (3.4e38), which needs resolution < 1.6e14; one voxel's squared length must
/// stay a normal float (above FLT_MIN, 1.2e-38), which needs resolution > 1.1e-19. The
/// bounds keep many orders of magnitude from both limits.
constexpr double kMinResolution = 1e-9;
constexpr double kMaxResolution = 1e9;

/// Threads used to trace rays: a request above this is capped to it (0 means all cores).
constexpr int kMaxThreads = 256;

/// Log-odds every probability of a map model must stay within: OctoMap's .bt reader marks
/// inner nodes with log-odds -200 (and takes any value within 1e-3 of it for one), so a
/// clamping bound near it would make free leaves read as inner nodes.
constexpr double kMaxModelLogOdds = 100.0;

/// The largest number of voxels a query may return when it expands pruned leaves into
/// voxels of the finest resolution (36 bytes each in Python: about 360 MB).
constexpr double kDefaultMaxVoxels = 1e7;

/// A pose's rotation block R is accepted when ||R^T R - I|| (Frobenius) is at most this:
/// tracking systems and text files with 6-8 digits give ~1e-4, float32 storage ~1e-7.
constexpr double kRotationTolerance = 1e-3;
/// Below this deviation a rotation is used exactly as given (re-orthonormalising it would
/// only move its last bits); above it, it is replaced by the nearest rotation.
constexpr double kRotationExact = 1e-9;

}  // namespace octofuse
