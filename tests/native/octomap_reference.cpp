// Native OctoMap reference: inserts point clouds with OctoMap's own insertPointCloud and
// writes the tree, so tests can compare octofuse's bytes and benchmarks its speed.
//
// usage: octomap_reference FRAMES RES MAXRANGE DISCRETIZE OUT.bt OUT.ot [HIT MISS]
// FRAMES is a binary file of frames, each: uint64 n, float32 origin[3], float32 xyz[n*3]
// (little-endian). All frames go into one tree, in order. Prints one line per frame:
// "frame <i> <milliseconds>".
#include <octomap/OcTree.h>

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <vector>

int main(int argc, char** argv) {
  if (argc != 7 && argc != 9) {
    std::cerr << "usage: octomap_reference FRAMES RES MAXRANGE DISCRETIZE OUT.bt OUT.ot [HIT MISS]\n";
    return 2;
  }
  std::ifstream in(argv[1], std::ios::binary);
  if (!in) {
    std::cerr << "cannot open " << argv[1] << "\n";
    return 2;
  }
  const double resolution = std::atof(argv[2]);
  const double max_range = std::atof(argv[3]);
  const bool discretize = std::atoi(argv[4]) != 0;
  octomap::OcTree tree(resolution);
  if (argc == 9) {
    tree.setProbHit(std::atof(argv[7]));
    tree.setProbMiss(std::atof(argv[8]));
  }

  for (int frame = 0;; ++frame) {
    std::uint64_t n = 0;
    if (!in.read(reinterpret_cast<char*>(&n), sizeof(n))) break;
    float origin[3];
    std::vector<float> xyz(n * 3);
    in.read(reinterpret_cast<char*>(origin), sizeof(origin));
    in.read(reinterpret_cast<char*>(xyz.data()), static_cast<std::streamsize>(xyz.size() * 4));
    if (!in) {
      std::cerr << "truncated frame " << frame << "\n";
      return 2;
    }
    const auto start = std::chrono::steady_clock::now();
    octomap::Pointcloud cloud;
    cloud.reserve(n);
    for (std::uint64_t i = 0; i < n; ++i) cloud.push_back(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
    tree.insertPointCloud(cloud, octomap::point3d(origin[0], origin[1], origin[2]), max_range,
                          false, discretize);
    const std::chrono::duration<double, std::milli> ms = std::chrono::steady_clock::now() - start;
    std::printf("frame %d %.3f\n", frame, ms.count());
  }
  if (!tree.write(argv[6])) return 1;
  if (!tree.writeBinary(argv[5])) return 1;
  return 0;
}
