// Stage 2 of every insertion: rays become an update set (each key once, with its log-odds
// change; the free updates first). One integrator per measurement model: OctoMap's constant
// hit/miss model (integrate/constant.cpp, byte-identical to insertPointCloud), the
// range-dependent model (integrate/range_model.cpp, docs/sensor_models.md); and for depth
// images and LiDAR range images the projective integrators (integrate/projective.cpp,
// integrate/projective_scan.cpp), which find free space from the image instead of the rays.
#pragma once

#include "octofuse/measurement.hpp"
#include "octofuse/rays/rays.hpp"
#include "octofuse/tree/sharded_update.hpp"

#include <cstdint>
#include <optional>
#include <vector>

namespace octofuse {

/// One insert's log-odds: a hit's and a miss's (the sensor's or the map's).
struct LogOddsModel {
  float hit;
  float miss;
};

/// OctoMap's computeUpdate on several threads: free keys along each ray (end excluded), the
/// hits' end keys occupied, a key in both occupied; each with the model's log-odds.
/// Fills stats.free_voxels, occupied_voxels, trace_ms, partition_ms.
std::vector<KeyUpdate> integrateConstant(const KeySpace& space, const RaySet& rays,
                                         LogOddsModel model, int threads, InsertStats& stats);

/// The range-dependent model: each ray's σ weights its hit (the chance its return lies in the
/// end voxel) and its misses (the chance the surface lies beyond the voxel); a key takes its
/// strongest evidence, occupied wins. Without σ (rays.sigma empty) every weight is 1.
std::vector<KeyUpdate> integrateRanged(const KeySpace& space, const RaySet& rays,
                                       LogOddsModel model, int threads, InsertStats& stats);

/// The projective integrator of a depth image: free space by projecting every voxel of the
/// camera's frustum into the image; occupied voxels the end points' keys. Returns nothing
/// when tracing the rays is cheaper (a frame of far, sparse pixels): the caller integrates
/// the exact way. Fills the counts and times of stats. With `colors` (a batch of colours, no
/// segments yet): one segment per band of rows, the colour points the exact path's rays give
/// (the same back-projected points, in pixel order).
template <typename T>
std::optional<std::vector<KeyUpdate>> integrateProjective(
    const KeySpace& space, const T* depth, std::size_t height, std::size_t width,
    const PinholeCamera& camera, const Pose& pose, const InsertOptions& options,
    LogOddsModel model, int threads, InsertStats& stats, ColorBatch* colors = nullptr);

/// The projective integrator of a LiDAR range image: free space by projecting the voxels the
/// sweep's rays reach onto the rings and columns of `layout` (spherical projection, scanner
/// at `pose`) within a radius chosen by estimated cost, the rays' parts beyond it traced;
/// occupied voxels the hits' end keys. `rays` is the scanner ray source's set of the image,
/// finished (finishRays without discretize). Returns nothing when tracing whole rays is
/// estimated cheaper (most sweeps, against the dense trace; OCTOFUSE_ALWAYS_PROJECT set:
/// never) or the layout has no range image to project onto (per-beam directions, a single
/// ring): the caller integrates the exact way. Fills free_voxels, occupied_voxels and the
/// times of stats.
std::optional<std::vector<KeyUpdate>> integrateScanProjective(
    const KeySpace& space, const RaySet& rays, const BeamLayout& layout, const Pose& pose,
    LogOddsModel model, int threads, InsertStats& stats);

/// The range model's weights: of a hit, erf(res / (2 sqrt(2) sigma)); of a voxel that a ray
/// of `range` leaves at distance `exit`, Phi((range - exit) / sigma). 1 for sigma <= 0.
float hitWeight(double sigma, double resolution);
float missWeight(double sigma, double range, double exit);

}  // namespace octofuse
