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
//        octomap_ops colorinsert CFRAMES RES MAXRANGE OUT.ot
//            (a ColorOcTree user: insertPointCloud, then integrateNodeColor for each point
//            insertPointCloud marks (within MAXRANGE), per frame; updateInnerOccupancy, write.
//            CFRAMES: FRAMES with uint8 rgb[n*3] after each frame's points)
//        octomap_ops stamped FRAMES RES T0 STEP THRES NOW OUT.ot
//            (OcTreeStamped: frame i inserted while time() returns T0 + i*STEP; then, if
//            THRES >= 0, degradeOutdatedNodes(THRES) while time() returns NOW; prints the
//            leaves "k0 k1 k2 depth log-odds stamp")
//        octomap_ops changes FRAMES RES
//            (OcTree with enableChangeDetection: after each frame "frame i", then its changed
//            keys "k0 k1 k2 created"; reset after the frames with odd i)
//        octomap_ops despeckle IN.ot OUT.ot
//            (deleteNode on every occupied finest voxel with no occupied neighbour among the 26,
//            with 1.9.7's abort when a branch empties mended: deleteNodeReleased)
#include <octomap/ColorOcTree.h>
#include <octomap/OcTree.h>
#include <octomap/OcTreeStamped.h>

#include <ctime>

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

// OcTreeStamped reads time(NULL) at every update (in the library and in its header's inline
// node code): this program's time() is what it sees (the executable's definition interposes
// libc's), so stamps are known numbers. -1: the real clock.
static long g_now = -1;
extern "C" time_t time(time_t* out) noexcept {
  timespec ts;
  clock_gettime(CLOCK_REALTIME, &ts);
  const time_t now = g_now >= 0 ? static_cast<time_t>(g_now) : ts.tv_sec;
  if (out) *out = now;
  return now;
}

// OcTreeBaseImpl::deleteNodeRecurs of 1.9.7, line for line, with one line added: an inner
// node left without children has its (empty) child array freed before it is deleted. Debian's
// liboctomap aborts there (~OcTreeDataNode asserts children == NULL); a release build leaks
// the array. The tree is the one deleteNode gives.
template <typename Node>
struct NodeChildren : Node {
  static octomap::AbstractOcTreeNode**& of(Node& n) { return n.*(&NodeChildren::children); }
};
static bool deleteNodeRecurs(OcTree& tree, octomap::OcTreeNode* node, unsigned depth,
                             unsigned max_depth, const octomap::OcTreeKey& key) {
  if (depth >= max_depth) return true;
  const unsigned pos = octomap::computeChildIdx(key, tree.getTreeDepth() - 1 - depth);
  if (!tree.nodeChildExists(node, pos)) {
    if (!tree.nodeHasChildren(node) && node != tree.getRoot())
      tree.expandNode(node);
    else
      return false;
  }
  octomap::OcTreeNode* child = tree.getNodeChild(node, pos);
  const bool delete_child = deleteNodeRecurs(tree, child, depth + 1, max_depth, key);
  if (delete_child) {
    auto& grandchildren = NodeChildren<octomap::OcTreeNode>::of(*child);  // the added line
    delete[] grandchildren, grandchildren = nullptr;
    tree.deleteNodeChild(node, pos);
    if (!tree.nodeHasChildren(node)) return true;
    node->updateOccupancyChildren();
  }
  return false;
}
static void deleteNodeReleased(OcTree& tree, const octomap::OcTreeKey& key) {
  if (tree.getRoot()) deleteNodeRecurs(tree, tree.getRoot(), 0, tree.getTreeDepth(), key);
}

// One frame of a FRAMES file (octomap_reference.cpp's format), with colours if `rgb`.
static bool readFrame(std::ifstream& in, point3d& origin, octomap::Pointcloud& cloud,
                      std::vector<unsigned char>* rgb) {
  std::uint64_t n = 0;
  if (!in.read(reinterpret_cast<char*>(&n), sizeof(n))) return false;
  float o[3];
  std::vector<float> xyz(n * 3);
  in.read(reinterpret_cast<char*>(o), sizeof(o));
  in.read(reinterpret_cast<char*>(xyz.data()), static_cast<std::streamsize>(xyz.size() * 4));
  if (rgb) {
    rgb->resize(n * 3);
    in.read(reinterpret_cast<char*>(rgb->data()), static_cast<std::streamsize>(rgb->size()));
  }
  origin = point3d(o[0], o[1], o[2]);
  cloud.clear();
  for (std::uint64_t i = 0; i < n; ++i) cloud.push_back(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
  return static_cast<bool>(in);
}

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
  if (op == "colorinsert" && argc == 6) {
    std::ifstream in(argv[2], std::ios::binary);
    octomap::ColorOcTree tree(std::atof(argv[3]));
    const double max_range = std::atof(argv[4]);
    point3d origin;
    octomap::Pointcloud cloud;
    std::vector<unsigned char> rgb;
    while (readFrame(in, origin, cloud, &rgb)) {
      tree.insertPointCloud(cloud, origin, max_range, false, false);
      for (std::size_t i = 0; i < cloud.size(); ++i) {
        const point3d& p = cloud[i];
        if (max_range < 0 || (p - origin).norm() <= max_range)
          tree.integrateNodeColor(p.x(), p.y(), p.z(), rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]);
      }
    }
    tree.updateInnerOccupancy();
    return tree.write(argv[5]) ? 0 : 1;
  }
  if (op == "stamped" && argc == 9) {
    std::ifstream in(argv[2], std::ios::binary);
    octomap::OcTreeStamped tree(std::atof(argv[3]));
    const long t0 = std::atol(argv[4]), step = std::atol(argv[5]);
    const long thres = std::atol(argv[6]), now = std::atol(argv[7]);
    point3d origin;
    octomap::Pointcloud cloud;
    for (int frame = 0; readFrame(in, origin, cloud, nullptr); ++frame) {
      g_now = t0 + frame * step;
      tree.insertPointCloud(cloud, origin, -1, false, false);
    }
    if (thres >= 0) {
      g_now = now;
      tree.degradeOutdatedNodes(static_cast<unsigned int>(thres));
    }
    for (auto it = tree.begin_leafs(), end = tree.end_leafs(); it != end; ++it)
      std::printf("%u %u %u %u %.9g %u\n", it.getKey()[0], it.getKey()[1], it.getKey()[2],
                  it.getDepth(), it->getLogOdds(), it->getTimestamp());
    return tree.write(argv[8]) ? 0 : 1;
  }
  if (op == "changes" && argc == 4) {
    std::ifstream in(argv[2], std::ios::binary);
    OcTree tree(std::atof(argv[3]));
    tree.enableChangeDetection(true);
    point3d origin;
    octomap::Pointcloud cloud;
    for (int frame = 0; readFrame(in, origin, cloud, nullptr); ++frame) {
      tree.insertPointCloud(cloud, origin, -1, false, false);
      std::printf("frame %d\n", frame);
      for (auto it = tree.changedKeysBegin(); it != tree.changedKeysEnd(); ++it)
        std::printf("%u %u %u %d\n", it->first[0], it->first[1], it->first[2], it->second ? 1 : 0);
      if (frame % 2 == 1) tree.resetChangeDetection();
    }
    return 0;
  }
  if (op == "despeckle" && argc == 4) {
    auto tree = readOt(argv[2]);
    std::vector<octomap::OcTreeKey> speckles;
    for (auto it = tree->begin_leafs(), end = tree->end_leafs(); it != end; ++it) {
      if (it.getDepth() != tree->getTreeDepth() || !tree->isNodeOccupied(*it)) continue;
      bool neighbour = false;
      for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dz = -1; dz <= 1; ++dz) {
            if (!dx && !dy && !dz) continue;
            octomap::OcTreeKey k(it.getKey()[0] + dx, it.getKey()[1] + dy, it.getKey()[2] + dz);
            const octomap::OcTreeNode* n = tree->search(k);
            if (n && tree->isNodeOccupied(n)) neighbour = true;
          }
      if (!neighbour) speckles.push_back(it.getKey());
    }
    for (const auto& k : speckles) deleteNodeReleased(*tree, k);
    std::printf("%zu\n", speckles.size());
    return tree->write(argv[3]) ? 0 : 1;
  }
  std::cerr << "bad arguments\n";
  return 2;
}
