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
#include <octomap/OcTree.h>

#include <cstdio>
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
  std::cerr << "bad arguments\n";
  return 2;
}
