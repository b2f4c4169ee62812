// Instruction counts of one insertion path under valgrind's callgrind (bench/instructions.py
// builds and runs this): repeatable on a loaded machine, unlike wall-clock times.
//
// usage: instructions MODE FRAMES RES DISCRETIZE THREADS FIRST
//   MODE native | cloud      FRAMES in octomap_reference's format (uint64 n, float32 origin[3],
//                            float32 xyz[3n] per frame); native = OctoMap's insertPointCloud,
//                            cloud = octofuse's insertPointCloud
//   MODE projective | depth  FRAMES of depth images (uint32 h, w; float64 fx fy cx cy,
//                            min_range, max_range, pose[16] row-major; float32 depth[h*w]):
//                            octofuse's projective or exact depth-image path
// Every frame goes into one tree; instructions are collected from frame FIRST on.
#include <octomap/OcTree.h>
#include <valgrind/callgrind.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "octofuse/occupancy_map.hpp"

int main(int argc, char** argv) {
  if (argc != 7) {
    std::fprintf(stderr, "usage: instructions MODE FRAMES RES DISCRETIZE THREADS FIRST\n");
    return 2;
  }
  const std::string mode = argv[1];
  std::ifstream in(argv[2], std::ios::binary);
  const double res = std::atof(argv[3]);
  const bool discretize = std::atoi(argv[4]) != 0;
  const int threads = std::atoi(argv[5]);
  const int first = std::atoi(argv[6]);
  octomap::OcTree native(res);
  octofuse::OccupancyMap map(res, octofuse::MapModel{}, threads);
  octofuse::InsertOptions cloud_options;  // OctoMap's defaults: no max range
  cloud_options.discretize = discretize;
  for (int frame = 0;; ++frame) {
    if (mode == "native" || mode == "cloud") {
      std::uint64_t n = 0;
      if (!in.read(reinterpret_cast<char*>(&n), sizeof(n))) break;
      float origin[3];
      std::vector<float> xyz(n * 3);
      in.read(reinterpret_cast<char*>(origin), sizeof(origin));
      in.read(reinterpret_cast<char*>(xyz.data()), static_cast<std::streamsize>(xyz.size() * 4));
      if (frame == first) CALLGRIND_START_INSTRUMENTATION;
      if (mode == "native") {
        octomap::Pointcloud cloud;
        cloud.reserve(n);
        for (std::uint64_t i = 0; i < n; ++i)
          cloud.push_back(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
        native.insertPointCloud(cloud, octomap::point3d(origin[0], origin[1], origin[2]), -1,
                                false, discretize);
      } else {
        const double o[3] = {origin[0], origin[1], origin[2]};
        map.insertPointCloud(xyz.data(), n, o, cloud_options);
      }
    } else {
      std::uint32_t hw[2];
      if (!in.read(reinterpret_cast<char*>(hw), sizeof(hw))) break;
      double p[22];
      in.read(reinterpret_cast<char*>(p), sizeof(p));
      std::vector<float> depth(std::size_t{hw[0]} * hw[1]);
      in.read(reinterpret_cast<char*>(depth.data()),
              static_cast<std::streamsize>(depth.size() * 4));
      octofuse::Pose pose;
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) pose.rotation[3 * i + j] = p[6 + 4 * i + j];
        pose.translation[i] = p[6 + 4 * i + 3];
      }
      if (frame == first) CALLGRIND_START_INSTRUMENTATION;
      const octofuse::PinholeCamera camera{p[0], p[1], p[2], p[3], 1.0};
      octofuse::InsertOptions options;
      options.min_range = p[4];
      options.max_range = p[5];
      options.discretize = discretize && mode != "projective";
      options.method = mode == "projective" ? octofuse::Method::kProjective
                                            : octofuse::Method::kExact;
      map.insertDepthImage(depth.data(), hw[0], hw[1], camera, pose, options);
    }
  }
  CALLGRIND_STOP_INSTRUMENTATION;
  if (!in.eof()) {
    std::fprintf(stderr, "truncated frames file\n");
    return 2;
  }
  std::printf("nodes %zu %zu\n", native.size(), map.stats().nodes);
  return 0;
}
