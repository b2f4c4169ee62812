// Native OctoMap reference for the issue-16 operations: each written with OctoMap's own calls
// the plain way (expand the tree, walk its leaves), so tests can compare octofuse's trees
// (which never expand a whole tree) byte for byte.
//
// usage: octomap_ops merge A.ot B.ot add|max OUT.ot   (B's voxels into A: updateNode / max)
//        octomap_ops clearbox IN.ot x0 y0 z0 x1 y1 z1 OUT.ot   (known voxels in box -> clamp min)
//        octomap_ops crop IN.ot x0 y0 z0 x1 y1 z1 OUT.ot
//        octomap_ops unknown IN.ot x0 y0 z0 x1 y1 z1 DEPTH   (getUnknownLeafCenters, "x y z")
//        octomap_ops leaves IN.ot DEPTH                     (begin_leafs(DEPTH), "x y z size lo")
//        octomap_ops search IN.ot DEPTH < points            (search(p, DEPTH) log-odds or nan)
//        octomap_ops bbxinsert FRAMES RES x0 y0 z0 x1 y1 z1 OUT.ot
//            (insertPointCloud's computeUpdate, then updateNode only for keys inBBX; FRAMES as
//            octomap_reference.cpp reads them)
//        octomap_ops serverinsert FRAMES RES MINRANGE MAXRANGE OUT.ot
//            (octomap_server's insertScan: FRAMES alternate ground, non-ground clouds)
#include <octomap/OcTree.h>

#include <cstdint>
#include <cstdio>
#include <fstream>
#include <vector>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <memory>
#include <string>

using octomap::OcTree;
using octomap::point3d;

static std::unique_ptr<OcTree> readOt(const char* path) {
  octomap::AbstractOcTree* t = octomap::AbstractOcTree::read(path);
  OcTree* tree = dynamic_cast<OcTree*>(t);
  if (!tree) {
    std::cerr << "cannot read " << path << "\n";
    std::exit(2);
  }
  return std::unique_ptr<OcTree>(tree);
}

static point3d arg3(char** argv, int i) {
  return point3d(std::atof(argv[i]), std::atof(argv[i + 1]), std::atof(argv[i + 2]));
}

int main(int argc, char** argv) {
  if (argc < 3) return 2;
  const std::string op = argv[1];
  if (op == "merge" && argc == 6) {
    auto a = readOt(argv[2]);
    auto b = readOt(argv[3]);
    const bool add = std::strcmp(argv[4], "add") == 0;
    b->expand();
    for (auto it = b->begin_leafs(), end = b->end_leafs(); it != end; ++it) {
      const float v = it->getLogOdds();
      if (add) {
        a->updateNode(it.getKey(), v, false);
      } else {
        octomap::OcTreeNode* n = a->search(it.getKey());
        if (!n || v > n->getLogOdds()) a->setNodeValue(it.getKey(), v, false);
      }
    }
    return a->write(argv[5]) ? 0 : 1;
  }
  if ((op == "clearbox" || op == "crop") && argc == 10) {
    auto in = readOt(argv[2]);
    const point3d lo = arg3(argv, 3), hi = arg3(argv, 6);
    in->expand();
    OcTree cropped(in->getResolution());
    for (auto it = in->begin_leafs_bbx(lo, hi), end = in->end_leafs_bbx(); it != end; ++it) {
      if (op == "crop")
        cropped.setNodeValue(it.getKey(), it->getLogOdds(), false);
      else
        in->setNodeValue(it.getKey(), in->getClampingThresMinLog(), false);
    }
    if (op == "crop") return cropped.write(argv[9]) ? 0 : 1;
    in->prune();
    return in->write(argv[9]) ? 0 : 1;
  }
  if (op == "unknown" && argc == 10) {
    auto in = readOt(argv[2]);
    octomap::point3d_list centers;
    in->getUnknownLeafCenters(centers, arg3(argv, 3), arg3(argv, 6), std::atoi(argv[9]));
    for (const point3d& c : centers) std::printf("%.9g %.9g %.9g\n", c.x(), c.y(), c.z());
    return 0;
  }
  if (op == "leaves" && argc == 4) {
    auto in = readOt(argv[2]);
    for (auto it = in->begin_leafs(std::atoi(argv[3])), end = in->end_leafs(); it != end; ++it) {
      const point3d c = it.getCoordinate();
      std::printf("%.9g %.9g %.9g %.9g %.9g\n", c.x(), c.y(), c.z(), it.getSize(),
                  it->getLogOdds());
    }
    return 0;
  }
  if (op == "search" && argc == 4) {
    auto in = readOt(argv[2]);
    const unsigned depth = std::atoi(argv[3]);
    double x, y, z;
    while (std::scanf("%lf %lf %lf", &x, &y, &z) == 3) {
      octomap::OcTreeNode* n = in->search(x, y, z, depth);
      if (n) std::printf("%.9g\n", n->getLogOdds());
      else std::printf("nan\n");
    }
    return 0;
  }
  if (op == "bbxinsert" && argc == 11) {
    std::ifstream in(argv[2], std::ios::binary);
    OcTree tree(std::atof(argv[3]));
    point3d bbx_min = arg3(argv, 4), bbx_max = arg3(argv, 7);
    tree.setBBXMin(bbx_min);
    tree.setBBXMax(bbx_max);
    for (;;) {
      std::uint64_t n = 0;
      if (!in.read(reinterpret_cast<char*>(&n), sizeof(n))) break;
      float origin[3];
      std::vector<float> xyz(n * 3);
      in.read(reinterpret_cast<char*>(origin), sizeof(origin));
      in.read(reinterpret_cast<char*>(xyz.data()), static_cast<std::streamsize>(xyz.size() * 4));
      octomap::Pointcloud cloud;
      for (std::uint64_t i = 0; i < n; ++i) cloud.push_back(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
      octomap::KeySet free_cells, occupied_cells;
      tree.computeUpdate(cloud, point3d(origin[0], origin[1], origin[2]), free_cells,
                         occupied_cells, -1);
      for (const auto& k : free_cells)
        if (!occupied_cells.count(k) && tree.inBBX(k)) tree.updateNode(k, false, false);
      for (const auto& k : occupied_cells)
        if (tree.inBBX(k)) tree.updateNode(k, true, false);
    }
    return tree.write(argv[10]) ? 0 : 1;
  }
  if (op == "serverinsert" && argc == 7) {
    std::ifstream in(argv[2], std::ios::binary);
    OcTree tree(std::atof(argv[3]));
    const double min_range = std::atof(argv[4]), max_range = std::atof(argv[5]);
    octomap::KeySet free_cells, occupied_cells;
    octomap::KeyRay ray;
    for (int frame = 0;; ++frame) {
      std::uint64_t n = 0;
      if (!in.read(reinterpret_cast<char*>(&n), sizeof(n))) break;
      float o[3];
      std::vector<float> xyz(n * 3);
      in.read(reinterpret_cast<char*>(o), sizeof(o));
      in.read(reinterpret_cast<char*>(xyz.data()), static_cast<std::streamsize>(xyz.size() * 4));
      const point3d origin(o[0], o[1], o[2]);
      const bool is_ground = frame % 2 == 0;
      for (std::uint64_t i = 0; i < n; ++i) {
        point3d p(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
        const double r = (p - origin).norm();
        if (min_range > 0 && r < min_range) continue;
        if (is_ground) {
          if (max_range > 0 && r > max_range) p = origin + (p - origin).normalized() * max_range;
          if (tree.computeRayKeys(origin, p, ray)) free_cells.insert(ray.begin(), ray.end());
        } else if (max_range < 0 || r <= max_range) {
          if (tree.computeRayKeys(origin, p, ray)) free_cells.insert(ray.begin(), ray.end());
          octomap::OcTreeKey k;
          if (tree.coordToKeyChecked(p, k)) occupied_cells.insert(k);
        } else {
          const point3d end = origin + (p - origin).normalized() * max_range;
          if (tree.computeRayKeys(origin, end, ray)) {
            free_cells.insert(ray.begin(), ray.end());
            octomap::OcTreeKey k;
            if (tree.coordToKeyChecked(end, k)) free_cells.insert(k);
          }
        }
      }
      if (is_ground) continue;
      for (const auto& k : free_cells)
        if (!occupied_cells.count(k)) tree.updateNode(k, false);
      for (const auto& k : occupied_cells) tree.updateNode(k, true);
      free_cells.clear();
      occupied_cells.clear();
    }
    return tree.write(argv[6]) ? 0 : 1;
  }
  std::cerr << "bad arguments\n";
  return 2;
}
