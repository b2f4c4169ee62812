// octofuse._core: the raw binding of the C++ core. Private: users meet octofuse.OccupancyMap,
// which validates shapes and dtypes first; the checks here only keep bad arrays from
// reaching C++.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <cstdint>
#include <optional>

#include "octofuse/occupancy_map.hpp"
#include "octofuse/util/parallel.hpp"

namespace py = pybind11;
using octofuse::InsertStats;
using octofuse::OccupancyMap;

namespace {

template <typename T>
using CArray = py::array_t<T, py::array::c_style | py::array::forcecast>;

CArray<double> points3(const py::handle& obj, const char* name) {
  auto a = CArray<double>::ensure(obj);
  if (!a || a.ndim() != 2 || a.shape(1) != 3)
    throw py::value_error(std::string(name) + " must be an (N, 3) array");
  return a;
}

// A per-point query: an (N, 3) array in, one value per point out, the GIL released.
template <typename Out, typename Query>
py::array_t<Out> perPoint(const py::handle& points, Query query) {
  auto a = points3(points, "points");
  py::array_t<Out> out(a.shape(0));
  const double* p = a.data();
  Out* o = out.mutable_data();
  const auto n = static_cast<std::size_t>(a.shape(0));
  {
    py::gil_scoped_release release;
    query(p, n, o);
  }
  return out;
}

octofuse::Pose toPose(const py::handle& obj) {
  auto a = CArray<double>::ensure(obj);
  if (!a || a.ndim() != 2 || a.shape(0) != 4 || a.shape(1) != 4)
    throw py::value_error("pose must be a 4x4 array");
  auto m = a.unchecked<2>();
  octofuse::Pose pose;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) pose.rotation[3 * i + j] = m(i, j);
    pose.translation[i] = m(i, 3);
  }
  if (m(3, 0) != 0 || m(3, 1) != 0 || m(3, 2) != 0 || m(3, 3) != 1)
    throw py::value_error("pose is not rigid: its last row is not [0, 0, 0, 1]");
  return pose;
}

py::array_t<double> fromPose(const octofuse::Pose& pose) {
  py::array_t<double> out({4, 4});
  auto m = out.mutable_unchecked<2>();
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) m(i, j) = pose.rotation[3 * i + j];
    m(i, 3) = pose.translation[i];
    m(3, i) = 0.0;
  }
  m(3, 3) = 1.0;
  return out;
}

// An optional per-element float array (the range model's σ) of `n` elements, or none.
std::optional<CArray<float>> perElement(const py::object& obj, std::size_t n, const char* what) {
  if (obj.is_none()) return std::nullopt;
  auto a = CArray<float>::ensure(obj);
  if (!a || static_cast<std::size_t>(a.size()) != n)
    throw py::value_error(std::string("sigma must hold one value per ") + what);
  return a;
}

// Optional colours (3 uint8 per element, shaped as `shape` says), or none.
std::optional<CArray<std::uint8_t>> colorsOf(const py::object& obj, std::size_t n,
                                             const char* what) {
  if (obj.is_none()) return std::nullopt;
  auto a = CArray<std::uint8_t>::ensure(obj);
  if (!a || static_cast<std::size_t>(a.size()) != 3 * n ||
      a.shape(a.ndim() - 1) != 3)
    throw py::value_error(std::string(what));
  return a;
}

template <typename A>
const typename A::value_type* dataOf(const std::optional<A>& a) {
  return a ? a->data() : nullptr;
}

// Calls f with a value of the depth image's element type: uint16, float, or double (any
// other type is converted to double).
template <typename F>
auto byDepthType(const py::array& depth, F f) {
  if (depth.dtype().is(py::dtype::of<std::uint16_t>())) return f(std::uint16_t{});
  if (depth.dtype().is(py::dtype::of<float>())) return f(float{});
  return f(double{});
}

// Calls f with float for float32 arrays, double otherwise (converted).
template <typename F>
auto byFloatType(const py::array& a, F f) {
  if (a.dtype().is(py::dtype::of<float>())) return f(float{});
  return f(double{});
}

template <typename T>
py::array_t<T> vectorToArray(const std::vector<T>& v, std::size_t columns) {
  std::vector<py::ssize_t> shape{static_cast<py::ssize_t>(v.size() / columns)};
  if (columns > 1) shape.push_back(static_cast<py::ssize_t>(columns));
  py::array_t<T> out(shape);
  if (!v.empty()) std::memcpy(out.mutable_data(), v.data(), v.size() * sizeof(T));
  return out;
}

// ---- boxes and leaves ----
using Vec3 = std::array<double, 3>;

octofuse::Box toBox(const Vec3& lo, const Vec3& hi) {
  octofuse::Box box;
  for (int i = 0; i < 3; ++i) {
    box.min[i] = lo[i];
    box.max[i] = hi[i];
  }
  return box;
}

py::tuple leavesTuple(const octofuse::Leaves& leaves) {
  return py::make_tuple(vectorToArray(leaves.centers, 3), vectorToArray(leaves.sizes, 1),
                        vectorToArray(leaves.log_odds, 1));
}
// ---- end boxes and leaves ----

py::dict insertStatsDict(const InsertStats& s) {
  py::dict d;
  d["hits"] = s.hits;
  d["free_rays"] = s.free_rays;
  d["no_information"] = s.no_information;
  d["dropped"] = s.dropped;
  d["free_voxels"] = s.free_voxels;
  d["occupied_voxels"] = s.occupied_voxels;
  return d;
}

py::dict treeStatsDict(const octofuse::TreeStats& s) {
  py::dict d;
  d["resolution"] = s.resolution;
  d["nodes"] = s.nodes;
  d["leaves"] = s.leaves;
  d["occupied_leaves"] = s.occupied_leaves;
  d["free_leaves"] = s.free_leaves;
  d["memory_bytes"] = s.memory_bytes;
  d["occupied_volume"] = s.occupied_volume;
  d["free_volume"] = s.free_volume;
  return d;
}

std::string reprOf(const char* name, const py::dict& fields) {
  std::string out = std::string(name) + "(";
  bool first = true;
  for (auto item : fields) {
    if (!first) out += ", ";
    first = false;
    out += py::str(item.first).cast<std::string>() + "=" + py::repr(item.second).cast<std::string>();
  }
  return out + ")";
}

}  // namespace

PYBIND11_MODULE(_core, m) {
  m.doc() = "octofuse's C++ core (private; use octofuse.OccupancyMap).";
  py::register_exception<octofuse::InvalidArgument>(m, "InvalidArgument", PyExc_ValueError);
  py::register_exception<octofuse::InvalidTreeData>(m, "InvalidTreeData", PyExc_ValueError);

  m.attr("DEFAULT_PROB_HIT") = octofuse::kDefaultProbHit;
  m.attr("DEFAULT_PROB_MISS") = octofuse::kDefaultProbMiss;
  m.attr("DEFAULT_CLAMP_MIN") = octofuse::kDefaultClampMin;
  m.attr("DEFAULT_CLAMP_MAX") = octofuse::kDefaultClampMax;
  m.attr("DEFAULT_OCCUPANCY_THRESHOLD") = octofuse::kDefaultOccupancyThreshold;
  m.attr("KEY_OFFSET") = octofuse::kKeyOffset;
  m.attr("ROTATION_TOLERANCE") = octofuse::kRotationTolerance;
  m.attr("ROTATION_EXACT") = octofuse::kRotationExact;
  m.attr("MIN_RESOLUTION") = octofuse::kMinResolution;
  m.attr("MAX_RESOLUTION") = octofuse::kMaxResolution;
  m.attr("MAX_THREADS") = octofuse::kMaxThreads;
  m.def("shard_levels", &octofuse::shardLevels, py::arg("resolution"),
        "Levels below a shard's root for a resolution: shards 2^levels voxels wide (~1 m).");
  m.def(
      "pool_threads", [] { return octofuse::ThreadPool::instance().size(); },
      "Worker threads of the core's pool so far (started on first use, grown to the largest "
      "request, kept for the process).");
  m.attr("MAX_MODEL_LOG_ODDS") = octofuse::kMaxModelLogOdds;
  m.attr("DEFAULT_MAX_VOXELS") = octofuse::kDefaultMaxVoxels;

  m.def(
      "rigid_pose",
      [](const py::array& pose) { return fromPose(octofuse::rigidPose(toPose(pose))); },
      py::arg("pose"), "The pose rule: a 4x4 rigid pose, re-orthonormalised within tolerance.");
  m.def(
      "rotation_deviation",
      [](const py::array& pose) { return octofuse::rotationDeviation(toPose(pose)); },
      py::arg("pose"), "||R^T R - I|| (Frobenius) of a 4x4 pose's rotation block.");

  py::enum_<octofuse::LeafFilter>(m, "LeafFilter")
      .value("ALL", octofuse::LeafFilter::kAll)
      .value("OCCUPIED", octofuse::LeafFilter::kOccupied)
      .value("FREE", octofuse::LeafFilter::kFree);

  py::class_<InsertStats>(m, "InsertResult",
                          "What one insertion did; each input point, pixel or beam is counted "
                          "in exactly one of hits, free_rays, no_information and dropped.")
      .def(py::init([](std::size_t hits, std::size_t free_rays, std::size_t no_information,
                       std::size_t dropped, std::size_t free_voxels, std::size_t occupied_voxels) {
             return InsertStats{hits, free_rays, no_information, dropped, free_voxels,
                                occupied_voxels};
           }),
           py::arg("hits") = 0, py::arg("free_rays") = 0, py::arg("no_information") = 0,
           py::arg("dropped") = 0, py::arg("free_voxels") = 0, py::arg("occupied_voxels") = 0)
      .def_readonly("hits", &InsertStats::hits, "rays that marked their end voxel occupied")
      .def_readonly("free_rays", &InsertStats::free_rays,
                    "rays beyond max range (or without return) that only cleared space")
      .def_readonly("no_information", &InsertStats::no_information,
                    "pixels/beams ignored by the range rules (0, NaN, below min range)")
      .def_readonly("dropped", &InsertStats::dropped,
                    "non-finite points, points outside the key range, rays too long to trace")
      .def_readonly("free_voxels", &InsertStats::free_voxels, "distinct voxels updated as free")
      .def_readonly("occupied_voxels", &InsertStats::occupied_voxels,
                    "distinct voxels updated as occupied")
      .def_readonly("trace_ms", &InsertStats::trace_ms,
                    "milliseconds: the rays' keys into key sets (exact paths), or the image's "
                    "pixels and the frustum's voxels classified (projective)")
      .def_readonly("partition_ms", &InsertStats::partition_ms,
                    "milliseconds: the key sets merged into one update set (each key once, "
                    "occupied wins), the early aborts, the updates bucketed by shard")
      .def_readonly("update_ms", &InsertStats::update_ms,
                    "milliseconds: the tree update (paths to the shards, the shards on the "
                    "map's threads; or the serial update loop)")
      .def_readonly("compose_ms", &InsertStats::compose_ms,
                    "milliseconds: the tree nodes above the shards settled (pruned or set to "
                    "their children's maximum)")
      .def_readonly("color_ms", &InsertStats::color_ms,
                    "milliseconds: colour maps' colour pass (each point's colour blended into "
                    "the node holding it); 0 without colours")
      .def_readonly("projected", &InsertStats::projected,
                    "whether the projective method found the free space (False: the rays were "
                    "traced: method=\"exact\", a noise model, a 2D scan, or tracing was "
                    "cheaper for this frame); not part of as_dict, == and pickling")
      .def("times", [](const InsertStats& s) {
             py::dict d;
             d["trace_ms"] = s.trace_ms;
             d["partition_ms"] = s.partition_ms;
             d["update_ms"] = s.update_ms;
             d["compose_ms"] = s.compose_ms;
             d["color_ms"] = s.color_ms;
             return d;
           }, "the five stage times (milliseconds) as a dict; as_dict, == and pickling "
              "leave them out (they are measurements, not outcomes)")
      .def("as_dict", &insertStatsDict)
      .def("__eq__", [](const InsertStats& a, const InsertStats& b) {
        return insertStatsDict(a).equal(insertStatsDict(b));
      })
      .def("__repr__", [](const InsertStats& s) { return reprOf("InsertResult", insertStatsDict(s)); })
      .def(py::pickle([](const InsertStats& s) { return insertStatsDict(s); },
                      [](const py::dict& d) {
                        InsertStats s;
                        s.hits = d["hits"].cast<std::size_t>();
                        s.free_rays = d["free_rays"].cast<std::size_t>();
                        s.no_information = d["no_information"].cast<std::size_t>();
                        s.dropped = d["dropped"].cast<std::size_t>();
                        s.free_voxels = d["free_voxels"].cast<std::size_t>();
                        s.occupied_voxels = d["occupied_voxels"].cast<std::size_t>();
                        return s;
                      }));

  py::class_<octofuse::TreeStats>(m, "MapStats",
                                  "The tree's node and leaf counts (pruned leaves, as OctoMap "
                                  "counts them), memory and known volumes.")
      .def_readonly("resolution", &octofuse::TreeStats::resolution, "metres")
      .def_readonly("nodes", &octofuse::TreeStats::nodes, "inner nodes and leaves")
      .def_readonly("leaves", &octofuse::TreeStats::leaves, "leaves (a pruned leaf counts once)")
      .def_readonly("occupied_leaves", &octofuse::TreeStats::occupied_leaves)
      .def_readonly("free_leaves", &octofuse::TreeStats::free_leaves)
      .def_readonly("memory_bytes", &octofuse::TreeStats::memory_bytes,
                    "OctoMap's memoryUsage()")
      .def_readonly("occupied_volume", &octofuse::TreeStats::occupied_volume, "m^3")
      .def_readonly("free_volume", &octofuse::TreeStats::free_volume, "m^3")
      .def("as_dict", &treeStatsDict)
      .def("__eq__", [](const octofuse::TreeStats& a, const octofuse::TreeStats& b) {
        return treeStatsDict(a).equal(treeStatsDict(b));
      })
      .def("__repr__",
           [](const octofuse::TreeStats& s) { return reprOf("MapStats", treeStatsDict(s)); });

  // ---- results of the operations on trees ----
  py::enum_<octofuse::MergeMode>(m, "MergeMode")
      .value("ADD", octofuse::MergeMode::kAdd)
      .value("MAX", octofuse::MergeMode::kMax);
  py::class_<octofuse::MergeStats>(m, "MergeResult", "What a merge did, in finest voxels.")
      .def_readonly("voxels", &octofuse::MergeStats::voxels,
                    "finest voxels of the other map applied")
      .def_readonly("added", &octofuse::MergeStats::added, "of these, unknown in this map before")
      .def("__repr__", [](const octofuse::MergeStats& s) {
        return "MergeResult(voxels=" + std::to_string(s.voxels) +
               ", added=" + std::to_string(s.added) + ")";
      });
  py::class_<octofuse::CompareStats>(m, "Comparison",
                                     "Two maps compared voxel by voxel at the finest resolution.")
      .def_readonly("both", &octofuse::CompareStats::both, "finest voxels known in both")
      .def_readonly("only_first", &octofuse::CompareStats::only_first, "known in the first only")
      .def_readonly("only_second", &octofuse::CompareStats::only_second,
                    "known in the second only")
      .def_readonly("agree", &octofuse::CompareStats::agree,
                    "voxels known in both with the same state")
      .def_readonly("occupied_free", &octofuse::CompareStats::occupied_free,
                    "occupied in the first, free in the second")
      .def_readonly("free_occupied", &octofuse::CompareStats::free_occupied,
                    "free in the first, occupied in the second")
      .def_readonly("kld", &octofuse::CompareStats::kld,
                    "sum of KL(p_first || p_second) over voxels known in both (compare_octrees)")
      .def_readonly("max_abs_log_odds", &octofuse::CompareStats::max_abs_log_odds,
                    "largest |L_first - L_second| over voxels known in both")
      .def_property_readonly("agreement", [](const octofuse::CompareStats& s) {
        return s.both ? static_cast<double>(s.agree) / static_cast<double>(s.both) : 1.0;
      }, "agree / both (1.0 when no voxel is known in both)")
      .def("__repr__", [](const octofuse::CompareStats& s) {
        return "Comparison(both=" + std::to_string(s.both) + ", only_first=" +
               std::to_string(s.only_first) + ", only_second=" + std::to_string(s.only_second) +
               ", agree=" + std::to_string(s.agree) + ", kld=" + std::to_string(s.kld) + ")";
      });
  // ---- end results ----

  // -- what an insert is given (cpp/octofuse/measurement.hpp): typed, no sentinels
  py::enum_<octofuse::Method>(m, "Method", "How a depth or range image's free space is found.")
      .value("EXACT", octofuse::Method::kExact)
      .value("PROJECTIVE", octofuse::Method::kProjective);
  py::enum_<octofuse::RangeMode>(m, "RangeMode",
                                 "What a depth image's min/max range measure.")
      .value("DEPTH", octofuse::RangeMode::kDepth)
      .value("RAY", octofuse::RangeMode::kRay);
  py::class_<octofuse::PinholeCamera>(m, "PinholeCamera",
                                      "A pinhole depth camera: intrinsics (pixels), depth units.")
      .def(py::init([](double fx, double fy, double cx, double cy, double depth_scale) {
             return octofuse::PinholeCamera{fx, fy, cx, cy, depth_scale};
           }),
           py::arg("fx"), py::arg("fy"), py::arg("cx"), py::arg("cy"),
           py::arg("depth_scale") = 1.0)
      .def_readwrite("fx", &octofuse::PinholeCamera::fx)
      .def_readwrite("fy", &octofuse::PinholeCamera::fy)
      .def_readwrite("cx", &octofuse::PinholeCamera::cx)
      .def_readwrite("cy", &octofuse::PinholeCamera::cy)
      .def_readwrite("depth_scale", &octofuse::PinholeCamera::depth_scale);
  py::class_<octofuse::BeamLayout>(m, "BeamLayout",
                                   "A scanner's beams: rings (elevations) x columns (azimuths), "
                                   "radians, or a direction per beam.")
      .def(py::init([](std::vector<double> azimuth, std::vector<double> elevation,
                       std::vector<double> directions) {
             return octofuse::BeamLayout{std::move(azimuth), std::move(elevation),
                                         std::move(directions)};
           }),
           py::arg("azimuth") = std::vector<double>{},
           py::arg("elevation") = std::vector<double>{0.0},
           py::arg("directions") = std::vector<double>{})
      .def_readonly("azimuth", &octofuse::BeamLayout::azimuth)
      .def_readonly("elevation", &octofuse::BeamLayout::elevation)
      .def_property_readonly("beams", &octofuse::BeamLayout::beams);
  py::class_<octofuse::InsertOptions>(m, "InsertOptions", "One insert's options.")
      .def(py::init([](std::optional<double> prob_hit, std::optional<double> prob_miss,
                       double min_range, std::optional<double> max_range, bool discretize,
                       octofuse::Method method, std::size_t stride, octofuse::RangeMode mode) {
             return octofuse::InsertOptions{prob_hit, prob_miss, min_range, max_range,
                                            discretize, method, stride, mode};
           }),
           py::kw_only(), py::arg("prob_hit") = py::none(), py::arg("prob_miss") = py::none(),
           py::arg("min_range") = 0.0, py::arg("max_range") = py::none(),
           py::arg("discretize") = false, py::arg("method") = octofuse::Method::kExact,
           py::arg("stride") = 1, py::arg("range_mode") = octofuse::RangeMode::kDepth)
      .def_readwrite("prob_hit", &octofuse::InsertOptions::prob_hit)
      .def_readwrite("prob_miss", &octofuse::InsertOptions::prob_miss)
      .def_readwrite("min_range", &octofuse::InsertOptions::min_range)
      .def_readwrite("max_range", &octofuse::InsertOptions::max_range)
      .def_readwrite("discretize", &octofuse::InsertOptions::discretize)
      .def_readwrite("method", &octofuse::InsertOptions::method)
      .def_readwrite("stride", &octofuse::InsertOptions::stride)
      .def_readwrite("range_mode", &octofuse::InsertOptions::range_mode);

  py::enum_<octofuse::TreeKind>(m, "TreeKind", "Which OctoMap tree a map is.")
      .value("PLAIN", octofuse::TreeKind::kPlain)
      .value("COLOR", octofuse::TreeKind::kColor)
      .value("STAMPED", octofuse::TreeKind::kStamped);

  py::class_<OccupancyMap>(m, "_OccupancyMap")
      .def(py::init([](double resolution, double hit, double miss, double cmin, double cmax,
                       double thres, int threads, octofuse::TreeKind kind) {
             return new OccupancyMap(resolution, {hit, miss, cmin, cmax, thres}, threads, kind);
           }),
           py::arg("resolution"), py::arg("prob_hit"), py::arg("prob_miss"), py::arg("clamp_min"),
           py::arg("clamp_max"), py::arg("occupancy_threshold"), py::arg("threads"),
           py::arg("kind") = octofuse::TreeKind::kPlain)
      .def_property_readonly("kind", &OccupancyMap::kind)
      .def_property_readonly("resolution", &OccupancyMap::resolution)
      .def_property("threads", &OccupancyMap::threads, &OccupancyMap::setThreads)
      .def(
          "insert_point_cloud",
          [](OccupancyMap& self, const py::array& points, const Vec3& origin,
             const octofuse::InsertOptions& options, const py::object& sigma,
             const py::object& colors) {
            return byFloatType(points, [&](auto t) {
              using T = decltype(t);
              auto a = CArray<T>::ensure(points);
              if (!a || a.ndim() != 2 || a.shape(1) != 3)
                throw py::value_error("points must be an (N, 3) array");
              const auto n = static_cast<std::size_t>(a.shape(0));
              auto s = perElement(sigma, n, "point");
              auto c = colorsOf(colors, n, "colors must be an (N, 3) uint8 array as long as points");
              const octofuse::InsertExtras extras{dataOf(s), dataOf(c)};
              py::gil_scoped_release release;
              return self.insertPointCloud(a.data(), n, origin.data(), options, extras);
            });
          },
          py::arg("points"), py::arg("origin"), py::arg("options"), py::arg("sigma") = py::none(),
          py::arg("colors") = py::none())
      .def(
          "insert_depth_image",
          [](OccupancyMap& self, const py::array& depth, const octofuse::PinholeCamera& camera,
             const py::array& pose, const octofuse::InsertOptions& options,
             const py::object& sigma, const py::object& rgb) {
            auto p = toPose(pose);
            return byDepthType(depth, [&](auto t) {
              using T = decltype(t);
              auto a = CArray<T>::ensure(depth);
              if (!a || a.ndim() != 2) throw py::value_error("depth must be an (H, W) array");
              const auto h = static_cast<std::size_t>(a.shape(0));
              const auto w = static_cast<std::size_t>(a.shape(1));
              auto s = perElement(sigma, h * w, "pixel of the depth image");
              auto c = colorsOf(rgb, h * w, "rgb must be an (H, W, 3) uint8 array of the depth's size");
              if (c && (c->ndim() != 3 || c->shape(0) != a.shape(0) || c->shape(1) != a.shape(1)))
                throw py::value_error("rgb must be an (H, W, 3) uint8 array of the depth's size");
              const octofuse::InsertExtras extras{dataOf(s), dataOf(c)};
              py::gil_scoped_release release;
              return self.insertDepthImage(a.data(), h, w, camera, p, options, extras);
            });
          },
          py::arg("depth"), py::arg("camera"), py::arg("pose"), py::arg("options"),
          py::arg("sigma") = py::none(), py::arg("rgb") = py::none())
      .def(
          "insert_scan",
          [](OccupancyMap& self, const py::array& ranges, const octofuse::BeamLayout& layout,
             const py::array& pose, const octofuse::InsertOptions& options,
             const py::object& sigma) {
            auto p = toPose(pose);
            return byFloatType(ranges, [&](auto t) {
              using T = decltype(t);
              auto a = CArray<T>::ensure(ranges);
              if (!a || static_cast<std::size_t>(a.size()) != layout.beams())
                throw py::value_error("ranges must hold one value per beam of the layout (" +
                                      std::to_string(layout.beams()) + ")");
              auto s = perElement(sigma, layout.beams(), "beam");
              const octofuse::InsertExtras extras{dataOf(s), nullptr};
              py::gil_scoped_release release;
              return self.insertScan(a.data(), layout, p, options, extras);
            });
          },
          py::arg("ranges"), py::arg("layout"), py::arg("pose"), py::arg("options"),
          py::arg("sigma") = py::none())
      .def(
          "scan_ends",
          [](const OccupancyMap& self, const py::array& ranges, const octofuse::BeamLayout& layout,
             const py::array& pose, const octofuse::InsertOptions& options) {
            auto p = toPose(pose);
            return byFloatType(ranges, [&](auto t) {
              using T = decltype(t);
              auto a = CArray<T>::ensure(ranges);
              if (!a || static_cast<std::size_t>(a.size()) != layout.beams())
                throw py::value_error("ranges must hold one value per beam of the layout");
              std::vector<std::uint8_t> hits;
              std::vector<float> ends;
              {
                py::gil_scoped_release release;
                ends = self.scanEnds(a.data(), layout, p, options, hits);
              }
              py::array_t<bool> hit(static_cast<py::ssize_t>(hits.size()));
              std::copy(hits.begin(), hits.end(), hit.mutable_data());
              return py::make_tuple(vectorToArray(ends, 3), hit);
            });
          },
          py::arg("ranges"), py::arg("layout"), py::arg("pose"), py::arg("options"))
      .def(
          "update_voxels",
          [](OccupancyMap& self, const py::handle& points, const CArray<float>& log_odds,
             bool set) {
            auto a = points3(points, "points");
            if (log_odds.ndim() != 1 || log_odds.shape(0) != a.shape(0))
              throw py::value_error("log_odds must be a 1-D array as long as points");
            const double* p = a.data();
            const float* lo = log_odds.data();
            const auto n = static_cast<std::size_t>(a.shape(0));
            py::gil_scoped_release release;
            return self.updateVoxels(p, n, lo, set);
          },
          py::arg("points"), py::arg("log_odds"), py::arg("set"))
      .def(
          "occupancy",
          [](const OccupancyMap& self, const py::handle& points) {
            return perPoint<double>(points, [&](const double* p, std::size_t n, double* o) {
              self.occupancy(p, n, o);
            });
          },
          py::arg("points"))
      .def(
          "log_odds",
          [](const OccupancyMap& self, const py::handle& points) {
            return perPoint<float>(points, [&](const double* p, std::size_t n, float* o) {
              self.logOdds(p, n, o);
            });
          },
          py::arg("points"))
      .def(
          "classify",
          [](const OccupancyMap& self, const py::handle& points) {
            return perPoint<std::int8_t>(points, [&](const double* p, std::size_t n, std::int8_t* o) {
              self.classify(p, n, o);
            });
          },
          py::arg("points"))
      .def(
          "cast_rays",
          [](const OccupancyMap& self, const py::handle& origins, const py::handle& directions,
             std::optional<double> max_range_given, bool ignore_unknown) {
            const double max_range = max_range_given.value_or(-1.0);  // the core: <= 0, none
            auto o = points3(origins, "origins");
            auto d = points3(directions, "directions");
            if (o.shape(0) != d.shape(0))
              throw py::value_error("origins and directions must have the same length");
            const auto n = static_cast<std::size_t>(o.shape(0));
            py::array_t<bool> hit(o.shape(0));
            py::array_t<double> end({o.shape(0), py::ssize_t(3)});
            const double* po = o.data();
            const double* pd = d.data();
            auto* ph = reinterpret_cast<std::uint8_t*>(hit.mutable_data());
            double* pe = end.mutable_data();
            {
              py::gil_scoped_release release;
              self.castRays(po, pd, n, max_range, ignore_unknown, ph, pe);
            }
            return py::make_tuple(hit, end);
          },
          py::arg("origins"), py::arg("directions"), py::arg("max_range"),
          py::arg("ignore_unknown"))
      .def(
          "leaves",
          [](const OccupancyMap& self, octofuse::LeafFilter filter, bool expand,
             double max_voxels) {
            octofuse::Leaves leaves;
            {
              py::gil_scoped_release release;
              leaves = self.leaves(filter, expand, max_voxels);
            }
            return py::make_tuple(vectorToArray(leaves.centers, 3), vectorToArray(leaves.sizes, 1),
                                  vectorToArray(leaves.log_odds, 1));
          },
          py::arg("filter"), py::arg("expand"), py::arg("max_voxels"))
      .def(
          "leaf_count",
          [](const OccupancyMap& self, octofuse::LeafFilter filter, bool expand) {
            py::gil_scoped_release release;
            return self.leafCount(filter, expand);
          },
          py::arg("filter"), py::arg("expand"))
      .def("bounds",
           [](const OccupancyMap& self) -> py::object {
             std::array<double, 3> lo{}, hi{};
             if (!self.bounds(lo.data(), hi.data())) return py::none();
             return py::make_tuple(lo, hi);
           })
      .def("stats",
           [](const OccupancyMap& self) {
             octofuse::TreeStats s;
             {
               py::gil_scoped_release release;
               s = self.stats();
             }
             return s;
           })
      .def("clear", &OccupancyMap::clear, py::call_guard<py::gil_scoped_release>())
      .def("binary_bytes",
           [](const OccupancyMap& self) {
             std::string s;
             {
               py::gil_scoped_release release;
               s = self.binaryBytes();
             }
             return py::bytes(s);
           })
      .def("full_bytes",
           [](const OccupancyMap& self) {
             std::string s;
             {
               py::gil_scoped_release release;
               s = self.fullBytes();
             }
             return py::bytes(s);
           })
      .def_static(
          "from_bytes",
          [](const py::bytes& data, double hit, double miss, double cmin, double cmax,
             double thres, int threads) {
            std::string s = data;
            py::gil_scoped_release release;
            return OccupancyMap::fromBytes(s, {hit, miss, cmin, cmax, thres}, threads);
          },
          py::arg("data"), py::arg("prob_hit"), py::arg("prob_miss"), py::arg("clamp_min"),
          py::arg("clamp_max"), py::arg("occupancy_threshold"), py::arg("threads"))
      // ---- distributed runs (octofuse.distributed) ------------------------------------------
      .def("start_recording", &OccupancyMap::startRecording,
           py::call_guard<py::gil_scoped_release>())
      .def("take_recorded",
           [](OccupancyMap& self) {
             std::vector<std::vector<octofuse::KeyUpdate>> sets;
             {
               py::gil_scoped_release release;
               sets = self.takeRecorded();
             }
             py::list out;
             for (const auto& set : sets) {
               const auto n = static_cast<py::ssize_t>(set.size());
               py::array_t<std::uint16_t> keys({n, py::ssize_t(3)});
               py::array_t<float> log_odds(n);
               auto k = keys.mutable_unchecked<2>();
               auto v = log_odds.mutable_unchecked<1>();
               for (py::ssize_t i = 0; i < n; ++i) {
                 for (int a = 0; a < 3; ++a) k(i, a) = set[i].key[a];
                 v(i) = set[i].log_odds;
               }
               out.append(py::make_tuple(keys, log_odds));
             }
             return out;
           })
      .def(
          "apply_update_set",
          [](OccupancyMap& self, const CArray<std::uint16_t>& keys, const CArray<float>& log_odds) {
            if (keys.ndim() != 2 || keys.shape(1) != 3)
              throw py::value_error("keys must be an (N, 3) uint16 array");
            if (log_odds.ndim() != 1 || log_odds.shape(0) != keys.shape(0))
              throw py::value_error("log_odds must be a 1-D array as long as keys");
            const auto n = static_cast<std::size_t>(keys.shape(0));
            std::vector<octofuse::KeyUpdate> updates(n);
            auto k = keys.unchecked<2>();
            auto v = log_odds.unchecked<1>();
            for (std::size_t i = 0; i < n; ++i) {
              const auto ii = static_cast<py::ssize_t>(i);
              updates[i] = {octomap::OcTreeKey(k(ii, 0), k(ii, 1), k(ii, 2)), v(ii)};
              if (!std::isfinite(updates[i].log_odds))
                throw py::value_error("log_odds must be finite");
            }
            py::gil_scoped_release release;
            return self.applyUpdateSet(updates);
          },
          py::arg("keys"), py::arg("log_odds"))
      .def_static(
          "compose",
          [](const std::vector<OccupancyMap*>& parts, unsigned shard_levels, int threads) {
            py::gil_scoped_release release;
            return OccupancyMap::compose(parts, shard_levels, threads);
          },
          py::arg("parts"), py::arg("shard_levels"), py::arg("threads"))
      // ---- operations on trees (OctoMap/octomap_server parity) -------------------------------
      .def(
          "clear_box",
          [](OccupancyMap& self, const Vec3& lo, const Vec3& hi, double max_nodes,
             double max_voxels) {
            auto box = toBox(lo, hi);
            py::gil_scoped_release release;
            return self.clearBox(box, max_nodes, max_voxels);
          },
          py::arg("min"), py::arg("max"), py::arg("max_nodes"), py::arg("max_voxels"))
      .def(
          "crop",
          [](const OccupancyMap& self, const Vec3& lo, const Vec3& hi, double max_nodes) {
            auto box = toBox(lo, hi);
            py::gil_scoped_release release;
            return self.crop(box, max_nodes);
          },
          py::arg("min"), py::arg("max"), py::arg("max_nodes"))
      .def(
          "leaves_in_box",
          [](const OccupancyMap& self, const Vec3& lo, const Vec3& hi, octofuse::LeafFilter f) {
            auto box = toBox(lo, hi);
            octofuse::Leaves leaves;
            {
              py::gil_scoped_release release;
              leaves = self.leavesInBox(box, f);
            }
            return leavesTuple(leaves);
          },
          py::arg("min"), py::arg("max"), py::arg("filter"))
      .def(
          "merge",
          [](OccupancyMap& self, const OccupancyMap& other, octofuse::MergeMode mode,
             double max_voxels) {
            py::gil_scoped_release release;
            return self.merge(other, mode, max_voxels);
          },
          py::arg("other"), py::arg("mode"), py::arg("max_voxels"))
      .def(
          "compare",
          [](const OccupancyMap& self, const OccupancyMap& other) {
            py::gil_scoped_release release;
            return self.compare(other);
          },
          py::arg("other"))
      .def(
          "unknown_centers",
          [](const OccupancyMap& self, const Vec3& lo, const Vec3& hi, int depth,
             double max_voxels) {
            auto box = toBox(lo, hi);
            std::vector<double> c;
            {
              py::gil_scoped_release release;
              c = self.unknownCenters(box, depth, max_voxels);
            }
            return vectorToArray(c, 3);
          },
          py::arg("min"), py::arg("max"), py::arg("depth"), py::arg("max_voxels"))
      .def(
          "frontiers",
          [](const OccupancyMap& self, std::optional<Vec3> lo, std::optional<Vec3> hi,
             double max_voxels) {
            std::optional<octofuse::Box> box;
            if (lo && hi) box = toBox(*lo, *hi);
            std::vector<double> c;
            {
              py::gil_scoped_release release;
              c = self.frontiers(box ? &*box : nullptr, max_voxels);
            }
            return vectorToArray(c, 3);
          },
          py::arg("min"), py::arg("max"), py::arg("max_voxels"))
      .def(
          "speckles",
          [](const OccupancyMap& self) {
            std::vector<double> c;
            {
              py::gil_scoped_release release;
              c = self.speckles();
            }
            return vectorToArray(c, 3);
          })
      .def(
          "log_odds_at_depth",
          [](const OccupancyMap& self, const py::handle& points, int depth) {
            return perPoint<float>(points, [&](const double* p, std::size_t n, float* o) {
              self.logOddsAtDepth(p, n, depth, o);
            });
          },
          py::arg("points"), py::arg("depth"))
      .def(
          "leaves_at_depth",
          [](const OccupancyMap& self, int depth, octofuse::LeafFilter f) {
            octofuse::Leaves leaves;
            {
              py::gil_scoped_release release;
              leaves = self.leavesAtDepth(depth, f);
            }
            return leavesTuple(leaves);
          },
          py::arg("depth"), py::arg("filter"))
      .def(
          "coarsen",
          [](const OccupancyMap& self, int levels) {
            py::gil_scoped_release release;
            return self.coarsen(levels);
          },
          py::arg("levels"))
      .def(
          "set_insert_box",
          [](OccupancyMap& self, std::optional<Vec3> lo, std::optional<Vec3> hi) {
            if (!lo || !hi) return self.setInsertBox(nullptr);
            auto box = toBox(*lo, *hi);
            self.setInsertBox(&box);
          },
          py::arg("min"), py::arg("max"))
      .def("insert_box", [](const OccupancyMap& self) -> py::object {
        octofuse::Box box;
        if (!self.insertBox(box)) return py::none();
        return py::make_tuple(Vec3{box.min[0], box.min[1], box.min[2]},
                              Vec3{box.max[0], box.max[1], box.max[2]});
      })
      .def(
          "insert_segmented_cloud",
          [](OccupancyMap& self, const py::handle& ground, const py::handle& nonground,
             const Vec3& origin, const octofuse::InsertOptions& options) {
            auto g = points3(ground, "ground");
            auto ng = points3(nonground, "nonground");
            const double* pg = g.data();
            const double* png = ng.data();
            const auto n_g = static_cast<std::size_t>(g.shape(0));
            const auto n_ng = static_cast<std::size_t>(ng.shape(0));
            py::gil_scoped_release release;
            return self.insertSegmentedCloud(pg, n_g, png, n_ng, origin.data(), options);
          },
          py::arg("ground"), py::arg("nonground"), py::arg("origin"), py::arg("options"))
      // ---- tree kinds: colour, time stamps, change detection, speckles ----------------------
      .def(
          "colors",
          [](const OccupancyMap& self, const py::handle& points) {
            auto a = points3(points, "points");
            py::array_t<std::uint8_t> out({a.shape(0), py::ssize_t(3)});
            const double* p = a.data();
            std::uint8_t* o = out.mutable_data();
            const auto n = static_cast<std::size_t>(a.shape(0));
            {
              py::gil_scoped_release release;
              self.colors(p, n, o);
            }
            return out;
          },
          py::arg("points"))
      .def(
          "colored_leaves",
          [](const OccupancyMap& self, octofuse::LeafFilter filter, bool expand,
             double max_voxels) {
            octofuse::Leaves leaves;
            {
              py::gil_scoped_release release;
              leaves = self.coloredLeaves(filter, expand, max_voxels);
            }
            return py::make_tuple(vectorToArray(leaves.centers, 3), vectorToArray(leaves.sizes, 1),
                                  vectorToArray(leaves.log_odds, 1),
                                  vectorToArray(leaves.colors, 3));
          },
          py::arg("filter"), py::arg("expand"), py::arg("max_voxels"))
      .def(
          "set_time",
          [](OccupancyMap& self, std::optional<unsigned int> seconds) {
            self.setTime(seconds.has_value(), seconds.value_or(0));
          },
          py::arg("seconds"))
      .def("time",
           [](const OccupancyMap& self) -> std::optional<unsigned int> {
             unsigned int s = 0;
             if (!self.time(s)) return std::nullopt;
             return s;
           })
      .def_property(
          "auto_decay",
          [](const OccupancyMap& self) -> std::optional<double> {
            const double v = self.autoDecay();
            return v < 0 ? std::nullopt : std::optional<double>(v);
          },
          [](OccupancyMap& self, std::optional<double> seconds) {
            if (seconds && !(*seconds >= 0))
              throw py::value_error("auto_decay must be >= 0 seconds (or None: off)");
            self.setAutoDecay(seconds.value_or(-1.0));  // the core: < 0, off
          })
      .def("decay", &OccupancyMap::decay, py::arg("older_than"), py::arg("now"),
           py::call_guard<py::gil_scoped_release>())
      .def(
          "stamps",
          [](const OccupancyMap& self, const py::handle& points) {
            return perPoint<std::int64_t>(points, [&](const double* p, std::size_t n, std::int64_t* o) {
              self.stamps(p, n, o);
            });
          },
          py::arg("points"))
      .def_property("change_detection", &OccupancyMap::changeDetection,
                    &OccupancyMap::setChangeDetection)
      .def(
           "changed_keys",
           [](OccupancyMap& self, bool reset) {
             std::vector<octofuse::ChangedKey> changed;
             {
               py::gil_scoped_release release;
               changed = self.changedKeys(reset);
             }
             const auto n = static_cast<py::ssize_t>(changed.size());
             py::array_t<std::uint16_t> keys({n, py::ssize_t(3)});
             py::array_t<bool> created(n);
             auto k = keys.mutable_unchecked<2>();
             auto c = created.mutable_unchecked<1>();
             for (py::ssize_t i = 0; i < n; ++i) {
               for (int a = 0; a < 3; ++a) k(i, a) = changed[i].key[a];
               c(i) = changed[i].created;
             }
             return py::make_tuple(keys, created);
           },
           py::arg("reset"))
      .def("reset_change_detection", &OccupancyMap::resetChangeDetection,
           py::call_guard<py::gil_scoped_release>())
      .def_property("update_tracking", &OccupancyMap::updateTracking,
                    &OccupancyMap::setUpdateTracking)
      .def(
          "updated_keys",
          [](OccupancyMap& self, bool reset) {
            std::vector<octomap::OcTreeKey> keys;
            {
              py::gil_scoped_release release;
              keys = self.updatedKeys(reset);
            }
            py::array_t<std::uint16_t> out({static_cast<py::ssize_t>(keys.size()), py::ssize_t(3)});
            auto k = out.mutable_unchecked<2>();
            for (std::size_t i = 0; i < keys.size(); ++i)
              for (int a = 0; a < 3; ++a) k(static_cast<py::ssize_t>(i), a) = keys[i][a];
            return out;
          },
          py::arg("reset"))
      .def("delete_speckles", &OccupancyMap::deleteSpeckles,
           py::call_guard<py::gil_scoped_release>())
#ifdef OCTOFUSE_HAVE_EDT
      .def(
          "distance_field",
          [](const OccupancyMap& self, const Vec3& lo, const Vec3& hi, double max_distance,
             bool unknown_occupied, const py::handle& points, bool grid, double max_voxels) {
            auto box = toBox(lo, hi);
            auto a = points3(points, "points");
            const double* p = a.data();
            const auto n = static_cast<std::size_t>(a.shape(0));
            octofuse::DistanceField f;
            {
              py::gil_scoped_release release;
              f = self.distanceField(box, max_distance, unknown_occupied, p, n, grid,
                                     max_voxels);
            }
            py::array_t<float> d(static_cast<py::ssize_t>(n));
            std::copy(f.distances.begin(), f.distances.end(), d.mutable_data());
            py::object g = py::none();
            if (grid) {
              py::array_t<float> arr({static_cast<py::ssize_t>(f.shape[0]),
                                      static_cast<py::ssize_t>(f.shape[1]),
                                      static_cast<py::ssize_t>(f.shape[2])});
              std::copy(f.grid.begin(), f.grid.end(), arr.mutable_data());
              g = arr;
            }
            return py::make_tuple(d, g, Vec3{f.first_center[0], f.first_center[1],
                                              f.first_center[2]}, f.max_distance);
          },
          py::arg("min"), py::arg("max"), py::arg("max_distance"), py::arg("unknown_occupied"),
          py::arg("points"), py::arg("grid"), py::arg("max_voxels"))
#endif
      ;
  m.attr("DEFAULT_MAX_NODES") = octofuse::kDefaultMaxSplitNodes;
#ifdef OCTOFUSE_HAVE_EDT
  m.attr("HAS_DISTANCE") = true;
#else
  m.attr("HAS_DISTANCE") = false;
#endif
  // ---- end of the operations on trees --------------------------------------------------


  m.def("hit_weight", &octofuse::hitWeight, py::arg("sigma"), py::arg("resolution"),
        "The range-dependent model's weight of a hit's log-odds.");
  m.def("miss_weight", &octofuse::missWeight, py::arg("sigma"), py::arg("range"),
        py::arg("exit"),
        "The range-dependent model's weight of a free voxel's log-odds.");
}
