// Reading OctoMap's .bt and .ot files safely.
//
// OctoMap's own readers trust their input: a truncated stream leaves bytes unread and
// uninitialised, and a node claiming children at the deepest level recurses past the
// tree's depth. So the header is parsed and the whole node stream walked here first;
// only bytes that form a complete tree of the right depth and size reach OctoMap.
#include <cmath>
#include <cstring>
#include <sstream>

#include "octofuse/occupancy_map.hpp"

namespace octofuse {

namespace {

constexpr const char* kBinaryMagic = "# Octomap OcTree binary file";
constexpr const char* kFullMagic = "# Octomap OcTree file";
constexpr unsigned kTreeDepth = 16;

struct Header {
  bool binary = false;
  std::string id;
  std::size_t size = 0;
  double resolution = 0.0;
  std::size_t data_offset = 0;
  bool has_size = false, has_resolution = false;
};

// A header line as it may appear in a message: printable ASCII, other bytes as \xNN (a
// header need not be UTF-8, and messages must be).
std::string printable(const std::string& line, std::size_t max_chars = 60) {
  std::string out;
  for (std::size_t i = 0; i < line.size() && i < max_chars; ++i) {
    const unsigned char c = static_cast<unsigned char>(line[i]);
    if (c >= 0x20 && c < 0x7f) {
      out += static_cast<char>(c);
    } else {
      static const char* hex = "0123456789abcdef";
      out += "\\x";
      out += hex[c >> 4];
      out += hex[c & 15];
    }
  }
  if (line.size() > max_chars) out += "...";
  return out;
}

std::string number(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

std::string firstLine(const std::string& data) {
  std::size_t end = data.find('\n');
  std::string line = data.substr(0, std::min<std::size_t>(end, 80));
  if (!line.empty() && line.back() == '\r') line.pop_back();
  return line;
}

Header parseHeader(const std::string& data) {
  Header h;
  const std::string first = firstLine(data);
  if (first.rfind(kBinaryMagic, 0) == 0)
    h.binary = true;
  else if (first.rfind(kFullMagic, 0) == 0)
    h.binary = false;
  else
    throw InvalidTreeData("not an OctoMap tree: the first line is not '" + std::string(kBinaryMagic) +
                          "' (.bt) or '" + kFullMagic + "' (.ot)");

  std::size_t pos = data.find('\n');
  while (true) {
    if (pos == std::string::npos) throw InvalidTreeData("truncated header: no 'data' line");
    const std::size_t start = pos + 1;
    pos = data.find('\n', start);
    std::string line = data.substr(start, pos == std::string::npos ? std::string::npos : pos - start);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    std::istringstream tokens(line);
    std::string key;
    tokens >> key;
    if (key == "data") {
      if (pos == std::string::npos) throw InvalidTreeData("truncated header: nothing after 'data'");
      h.data_offset = pos + 1;
      break;
    }
    if (key == "id") {
      tokens >> h.id;
    } else if (key == "size") {
      long long size = -1;
      if (!(tokens >> size) || size < 0)
        throw InvalidTreeData("bad 'size' line in header: '" + printable(line) + "'");
      h.size = static_cast<std::size_t>(size);
      h.has_size = true;
    } else if (key == "res") {
      if (!(tokens >> h.resolution) || !std::isfinite(h.resolution) || h.resolution <= 0)
        throw InvalidTreeData("bad 'res' line in header: '" + printable(line) + "'");
      if (h.resolution < kMinResolution || h.resolution > kMaxResolution)
        throw InvalidTreeData("header's resolution " + number(h.resolution) + " is outside [" +
                              number(kMinResolution) + ", " + number(kMaxResolution) +
                              "] m, the range OctoMap's float keys and rays handle");
      h.has_resolution = true;
    } else {
      throw InvalidTreeData("unknown header line: '" + printable(line) + "'");
    }
  }
  if (h.binary && h.id.empty()) h.id = "OcTree";
  // .bt files of every type hold occupancy only; .ot files of ColorOcTree add a colour to
  // every node, OcTreeStamped's hold the same bytes as OcTree's (its stamps are not written)
  if (h.id != "OcTree" && h.id != "ColorOcTree" && h.id != "OcTreeStamped")
    throw InvalidTreeData("tree type '" + printable(h.id) +
                          "' is not supported (only OcTree, ColorOcTree, OcTreeStamped)");
  if (!h.has_resolution) throw InvalidTreeData("header has no 'res' line");
  if (!h.has_size) throw InvalidTreeData("header has no 'size' line");
  return h;
}

// Walks the node stream without building anything; counts nodes and checks bounds.
class Walker {
 public:
  /// `extra` bytes follow each .ot node's log-odds (ColorOcTree: 3, its colour).
  Walker(const std::string& data, std::size_t offset, std::size_t extra = 0)
      : data_(data), pos_(offset), extra_(extra) {}

  std::size_t walkBinary() {
    std::size_t nodes = 1;
    walkBinaryNode(0, nodes);
    return nodes;
  }
  std::size_t walkFull() {
    std::size_t nodes = 0;
    walkFullNode(0, nodes);
    return nodes;
  }
  std::size_t position() const { return pos_; }

 private:
  const unsigned char* take(std::size_t n) {
    if (data_.size() - pos_ < n)
      throw InvalidTreeData("truncated tree data at byte " + std::to_string(pos_));
    const unsigned char* p = reinterpret_cast<const unsigned char*>(data_.data()) + pos_;
    pos_ += n;
    return p;
  }

  // .bt: two bytes per inner node, 2 bits per child: 01 free leaf, 10 occupied leaf,
  // 11 inner node (read in OctoMap's bit order: bit 2i set, bit 2i+1 clear = free).
  void walkBinaryNode(unsigned depth, std::size_t& nodes) {
    const unsigned char* bytes = take(2);
    int n_inner = 0;
    for (unsigned c = 0; c < 8; ++c) {
      const unsigned bits = (bytes[c / 4] >> (2 * (c % 4))) & 3u;
      if (bits == 0) continue;
      ++nodes;
      if (bits == 3) ++n_inner;
    }
    if (n_inner > 0 && depth + 1 >= kTreeDepth)
      throw InvalidTreeData("corrupt tree data: a node at depth " + std::to_string(depth + 1) +
                            " claims children (the tree has " + std::to_string(kTreeDepth) +
                            " levels)");
    for (int i = 0; i < n_inner; ++i) walkBinaryNode(depth + 1, nodes);
  }

  // .ot: a float log-odds value, then one byte with a bit per existing child.
  void walkFullNode(unsigned depth, std::size_t& nodes) {
    float value;
    const unsigned char* value_bytes = take(sizeof(float));
    std::memcpy(&value, value_bytes, sizeof(float));
    if (!std::isfinite(value))
      throw InvalidTreeData("corrupt tree data: non-finite log-odds at byte " +
                            std::to_string(pos_ - sizeof(float)));
    take(extra_);
    const unsigned char children = *take(1);
    ++nodes;
    if (children != 0 && depth >= kTreeDepth)
      throw InvalidTreeData("corrupt tree data: a leaf at depth " + std::to_string(depth) +
                            " claims children");
    for (unsigned c = 0; c < 8; ++c)
      if (children & (1u << c)) walkFullNode(depth + 1, nodes);
  }

  const std::string& data_;
  std::size_t pos_;
  std::size_t extra_;
};

template <typename Tree>
void setModel(Tree& tree, const MapModel& model) {
  tree.setProbHit(model.prob_hit);
  tree.setProbMiss(model.prob_miss);
  tree.setClampingThresMin(model.clamp_min);
  tree.setClampingThresMax(model.clamp_max);
  tree.setOccupancyThres(model.occupancy_threshold);
}

// OctoMap's reader on bytes walked (and so complete) already.
template <typename Tree>
std::unique_ptr<Tree> readChecked(const std::string& data, std::size_t offset, const Header& h,
                                  bool binary, const MapModel& model) {
  auto tree = std::make_unique<Tree>(h.resolution);
  setModel(*tree, model);
  if (h.size > 0) {
    std::istringstream in(data.substr(offset));
    if (binary)
      tree->readBinaryData(in);
    else
      tree->readData(in);
    if (!in || tree->size() != h.size)
      throw InvalidTreeData("OctoMap read " + std::to_string(tree->size()) + " nodes of the " +
                            std::to_string(h.size) + " checked");
  }
  return tree;
}

}  // namespace

TreeFile readTreeFile(const std::string& data, const MapModel& model) {
  const Header h = parseHeader(data);
  const bool color = !h.binary && h.id == "ColorOcTree";
  std::size_t nodes = 0;
  std::size_t end = h.data_offset;
  if (h.size > 0) {
    Walker walker(data, h.data_offset, color ? 3 : 0);
    nodes = h.binary ? walker.walkBinary() : walker.walkFull();
    end = walker.position();
  }
  if (nodes != h.size)
    throw InvalidTreeData("header says " + std::to_string(h.size) + " nodes but the data holds " +
                          std::to_string(nodes));
  if (end != data.size())
    throw InvalidTreeData(std::to_string(data.size() - end) + " unexpected bytes after the tree data");

  // OctoMap's .bt reader gives free leaves the clamping minimum's log-odds and takes any
  // value within 1e-3 of -200 for an inner node still to read: validateModel keeps the
  // clamps far from it, so the reader walks exactly the stream checked above.
  validateModel(model);
  TreeFile file;
  if (color)
    file.color = readChecked<octomap::ColorOcTree>(data, h.data_offset, h, false, model);
  else if (!h.binary && h.id == "OcTreeStamped")
    file.stamped = readChecked<StampedTree>(data, h.data_offset, h, false, model);
  else
    file.plain = readChecked<octomap::OcTree>(data, h.data_offset, h, h.binary, model);
  return file;
}

}  // namespace octofuse
