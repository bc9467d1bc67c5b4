// SPDX-License-Identifier: MIT
#include "formats/rig_file.h"

#include <algorithm>
#include <bit>
#include <cstring>
#include <limits>
#include <new>

#include "formats/file_read.h"
#include "formats/crc32.h"

static_assert(std::endian::native == std::endian::little,
              "the rig file is little-endian and read in place: big-endian hosts are not supported");

namespace skinffd::formats {

namespace {

using runtime::Affine3f;
using runtime::Driver;
using runtime::Lattice;

constexpr char kMagic[8] = {'S', 'K', 'F', 'D', 'R', 'I', 'G', '\x1A'};
constexpr size_t kHeaderBytes = 64;
constexpr size_t kSectionEntryBytes = 32;
constexpr size_t kSectionHeaderBytes = 64;  // each section starts with its counts
constexpr uint32_t kMaxSections = 64;
constexpr uint32_t kRequiredFlag = 1;
constexpr uint32_t kWeightFormatUnorm16 = 1;
constexpr uint32_t kIndexFormatU8 = 1;
constexpr uint32_t kIndexFormatU16 = 2;
constexpr uint32_t kMaxJointsForU8 = 256;
constexpr uint32_t kRotationOrderXyz = 0;

constexpr uint32_t Tag(const char (&s)[5]) {
  return uint32_t(uint8_t(s[0])) | uint32_t(uint8_t(s[1])) << 8 | uint32_t(uint8_t(s[2])) << 16 |
         uint32_t(uint8_t(s[3])) << 24;
}
constexpr uint32_t kTagSkeleton = Tag("SKEL");
constexpr uint32_t kTagGeometry = Tag("GEOM");
constexpr uint32_t kTagWeights = Tag("WGHT");
constexpr uint32_t kTagFfd = Tag("FFDL");
constexpr uint32_t kTagNames = Tag("NAME");
constexpr uint32_t kTagReport = Tag("RPRT");
constexpr uint32_t kTagTriangles = Tag("TRIS");
constexpr uint32_t kTagTangents = Tag("TANG");
// Triangles a rig may carry: 2^27 (twice the vertex limit, as a closed mesh has).
constexpr uint32_t kMaxTriangles = 1u << 27;

std::string TagText(uint32_t tag) {
  std::string s(4, ' ');
  for (int i = 0; i < 4; ++i) {
    const char c = char((tag >> (8 * i)) & 0xFF);
    s[i] = (c >= 32 && c < 127) ? c : '?';
  }
  return s;
}

size_t AlignUp(size_t n) { return (n + kRigFileAlignment - 1) & ~(kRigFileAlignment - 1); }

// Where each array of a section lies: arrays follow the section's 64-byte
// count header, each starting on a 64-byte boundary. Writer and reader both
// use these layouts, so they cannot disagree.
struct ArrayRef {
  size_t offset = 0;
  size_t bytes = 0;
};

class SectionLayout {
 public:
  ArrayRef Add(size_t bytes) {
    const ArrayRef ref{AlignUp(cursor_), bytes};
    cursor_ = ref.offset + bytes;
    if (bytes > 0) data_end_ = cursor_;
    arrays_.push_back(ref);
    return ref;
  }
  // The size the writer gives the section: every array at its place, an
  // empty last one's too (as 1.0 readers require).
  size_t total() const { return cursor_; }
  // Where its last bytes end: a reader also takes a section cut there.
  size_t data_end() const { return data_end_; }
  const std::vector<ArrayRef>& arrays() const { return arrays_; }

 private:
  size_t cursor_ = kSectionHeaderBytes;
  size_t data_end_ = kSectionHeaderBytes;
  std::vector<ArrayRef> arrays_;
};

struct SkeletonLayout {
  explicit SkeletonLayout(size_t J)
      : parents(l.Add(4 * J)),
        translations(l.Add(12 * J)),
        rotations(l.Add(16 * J)),
        scales(l.Add(12 * J)),
        parent_offsets(l.Add(sizeof(Affine3f) * J)),
        inverse_bind(l.Add(sizeof(Affine3f) * J)) {}
  SectionLayout l;
  ArrayRef parents, translations, rotations, scales, parent_offsets, inverse_bind;
};

struct GeometryLayout {
  GeometryLayout(size_t V, bool normals) : positions(l.Add(12 * V)), normals(l.Add(normals ? 12 * V : 0)) {}
  SectionLayout l;
  ArrayRef positions, normals;
};

struct WeightsLayout {
  WeightsLayout(size_t VK, size_t index_bytes) : joints(l.Add(index_bytes * VK)), weights(l.Add(2 * VK)) {}
  SectionLayout l;
  ArrayRef joints, weights;
};

struct FfdLayout {
  FfdLayout(size_t L, size_t D, size_t C, size_t N)
      : lattices(l.Add(sizeof(Lattice) * L)),
        drivers(l.Add(sizeof(Driver) * D)),
        coefficients(l.Add(4 * C)),
        keys(l.Add(4 * N)) {}
  SectionLayout l;
  ArrayRef lattices, drivers, coefficients, keys;
};

struct NamesLayout {
  NamesLayout(size_t J, size_t text) : skin_indices(l.Add(4 * J)), offsets(l.Add(4 * (J + 1))), text(l.Add(text)) {}
  SectionLayout l;
  ArrayRef skin_indices, offsets, text;
};

struct TangentsLayout {
  explicit TangentsLayout(size_t V) : tangents(l.Add(16 * V)) {}
  SectionLayout l;
  ArrayRef tangents;
};

struct TrianglesLayout {
  explicit TrianglesLayout(size_t T) : indices(l.Add(12 * T)) {}
  SectionLayout l;
  ArrayRef indices;
};

struct TextLayout {
  explicit TextLayout(size_t bytes) : text(l.Add(bytes)) {}
  SectionLayout l;
  ArrayRef text;
};

// ---------------------------------------------------------------- writing

class SectionWriter {
 public:
  SectionWriter(uint32_t tag, bool required, size_t total) : tag_(tag), required_(required), bytes_(total, '\0') {}
  void SetCount(int index, uint32_t value) { std::memcpy(&bytes_[4 * index], &value, 4); }
  template <typename T>
  void Put(const ArrayRef& ref, std::span<const T> values) {
    if (!values.empty()) std::memcpy(&bytes_[ref.offset], values.data(), values.size_bytes());
  }
  uint32_t tag() const { return tag_; }
  bool required() const { return required_; }
  const std::string& bytes() const { return bytes_; }

 private:
  uint32_t tag_;
  bool required_;
  std::string bytes_;
};

void PutU32(std::string& s, size_t at, uint32_t v) { std::memcpy(&s[at], &v, 4); }
void PutU64(std::string& s, size_t at, uint64_t v) { std::memcpy(&s[at], &v, 8); }

std::string Assemble(const std::vector<SectionWriter>& sections) {
  const size_t table_end = AlignUp(kHeaderBytes + kSectionEntryBytes * sections.size());
  size_t cursor = table_end;
  std::vector<size_t> offsets;
  for (const SectionWriter& s : sections) {
    offsets.push_back(cursor);
    cursor = AlignUp(cursor + s.bytes().size());
  }
  std::string file(cursor, '\0');
  std::memcpy(&file[0], kMagic, 8);
  const uint16_t version[2] = {kRigFileVersionMajor, kRigFileVersionMinor};
  std::memcpy(&file[8], version, 4);
  PutU32(file, 12, uint32_t(kHeaderBytes));
  PutU64(file, 16, file.size());
  PutU32(file, 24, uint32_t(sections.size()));
  for (size_t i = 0; i < sections.size(); ++i) {
    const SectionWriter& s = sections[i];
    const size_t at = kHeaderBytes + kSectionEntryBytes * i;
    PutU32(file, at, s.tag());
    PutU32(file, at + 4, s.required() ? kRequiredFlag : 0);
    PutU64(file, at + 8, offsets[i]);
    PutU64(file, at + 16, s.bytes().size());
    PutU32(file, at + 24, Crc32(s.bytes().data(), s.bytes().size()));
    std::memcpy(&file[offsets[i]], s.bytes().data(), s.bytes().size());
  }
  PutU32(file, 28, Crc32(&file[kHeaderBytes], kSectionEntryBytes * sections.size()));
  PutU32(file, 60, Crc32(&file[0], 60));
  return file;
}

}  // namespace

Status SerializeRig(const runtime::Rig& rig, const RigFileExtras& extras, std::string* bytes) {
  SKINFFD_RETURN_IF_ERROR(runtime::ValidateRig(rig));
  const runtime::Skeleton& s = rig.skeleton;
  const size_t J = s.joint_count, V = rig.vertex_count, K = rig.weights.influences;
  if (!extras.joint_names.empty() && extras.joint_names.size() != J)
    return Status::Error("rig file: " + std::to_string(extras.joint_names.size()) + " joint names for " +
                         std::to_string(J) + " joints");
  if (!extras.skin_indices.empty() && extras.skin_indices.size() != J)
    return Status::Error("rig file: skin indices do not match the joint count");

  std::vector<SectionWriter> sections;
  {
    SkeletonLayout lay(J);
    SectionWriter w(kTagSkeleton, true, lay.l.total());
    w.SetCount(0, uint32_t(J));
    w.SetCount(1, kRotationOrderXyz);
    w.Put(lay.parents, s.parents);
    w.Put(lay.translations, s.rest_translations);
    w.Put(lay.rotations, s.rest_rotations);
    w.Put(lay.scales, s.rest_scales);
    w.Put(lay.parent_offsets, s.parent_offsets);
    w.Put(lay.inverse_bind, s.inverse_bind);
    sections.push_back(std::move(w));
  }
  {
    GeometryLayout lay(V, !rig.rest_normals.empty());
    SectionWriter w(kTagGeometry, true, lay.l.total());
    w.SetCount(0, uint32_t(V));
    w.SetCount(1, rig.rest_normals.empty() ? 0 : 1);
    w.Put(lay.positions, rig.rest_positions);
    w.Put(lay.normals, rig.rest_normals);
    sections.push_back(std::move(w));
  }
  if (!rig.rest_tangents.empty()) {
    // Optional, so a reader that predates it loads the rig without tangents.
    TangentsLayout lay(V);
    SectionWriter w(kTagTangents, false, lay.l.total());
    w.SetCount(0, uint32_t(V));
    w.Put(lay.tangents, rig.rest_tangents);
    sections.push_back(std::move(w));
  }
  {
    // Joint indices at the smallest width the joint count allows, whatever
    // width the Rig holds them at (converted only if they differ).
    const bool u8 = J <= kMaxJointsForU8;
    WeightsLayout lay(V * K, u8 ? 1 : 2);
    SectionWriter w(kTagWeights, true, lay.l.total());
    w.SetCount(0, uint32_t(V));
    w.SetCount(1, uint32_t(K));
    w.SetCount(2, kWeightFormatUnorm16);
    w.SetCount(3, u8 ? kIndexFormatU8 : kIndexFormatU16);
    const runtime::SkinWeights& sw = rig.weights;
    if (u8 && !sw.joints8.empty()) {
      w.Put(lay.joints, sw.joints8);
    } else if (!u8 && !sw.joints.empty()) {
      w.Put(lay.joints, sw.joints);
    } else if (u8) {  // every index < J <= 256 (validated above)
      std::vector<uint8_t> narrow(sw.joints.begin(), sw.joints.end());
      w.Put(lay.joints, std::span<const uint8_t>(narrow));
    } else {
      std::vector<uint16_t> wide(sw.joints8.begin(), sw.joints8.end());
      w.Put(lay.joints, std::span<const uint16_t>(wide));
    }
    w.Put(lay.weights, sw.weights);
    sections.push_back(std::move(w));
  }
  if (!rig.drivers.empty() || !rig.lattices.empty()) {
    FfdLayout lay(rig.lattices.size(), rig.drivers.size(), rig.coefficients.size(), rig.driver_keys.size());
    SectionWriter w(kTagFfd, true, lay.l.total());
    w.SetCount(0, uint32_t(rig.lattices.size()));
    w.SetCount(1, uint32_t(rig.drivers.size()));
    w.SetCount(2, uint32_t(rig.coefficients.size()));
    w.SetCount(3, uint32_t(rig.driver_keys.size()));
    w.Put(lay.lattices, rig.lattices);
    w.Put(lay.drivers, rig.drivers);
    w.Put(lay.coefficients, rig.coefficients);
    w.Put(lay.keys, rig.driver_keys);
    sections.push_back(std::move(w));
  }
  if (!extras.joint_names.empty()) {
    std::string text;
    std::vector<uint32_t> offsets{0};
    for (const std::string& name : extras.joint_names) {
      text += name;
      offsets.push_back(uint32_t(text.size()));
    }
    std::vector<uint32_t> skin_indices = extras.skin_indices;
    if (skin_indices.empty())
      for (uint32_t j = 0; j < J; ++j) skin_indices.push_back(j);
    NamesLayout lay(J, text.size());
    SectionWriter w(kTagNames, false, lay.l.total());
    w.SetCount(0, uint32_t(J));
    w.SetCount(1, uint32_t(text.size()));
    w.Put(lay.skin_indices, std::span<const uint32_t>(skin_indices));
    w.Put(lay.offsets, std::span<const uint32_t>(offsets));
    w.Put(lay.text, std::span<const char>(text.data(), text.size()));
    sections.push_back(std::move(w));
  }
  if (!extras.triangles.empty()) {
    if (extras.triangles.size() % 3 != 0 || extras.triangles.size() / 3 > kMaxTriangles)
      return Status::Error("rig file: " + std::to_string(extras.triangles.size()) +
                           " triangle indices, not a multiple of 3 within the limit");
    for (uint32_t i : extras.triangles)
      if (i >= rig.vertex_count)
        return Status::Error("rig file: triangle index " + std::to_string(i) + " is not a vertex (" +
                             std::to_string(rig.vertex_count) + ")");
    TrianglesLayout lay(extras.triangles.size() / 3);
    SectionWriter w(kTagTriangles, false, lay.l.total());
    w.SetCount(0, uint32_t(extras.triangles.size() / 3));
    w.Put(lay.indices, std::span<const uint32_t>(extras.triangles));
    sections.push_back(std::move(w));
  }
  if (!extras.report_json.empty()) {
    TextLayout lay(extras.report_json.size());
    SectionWriter w(kTagReport, false, lay.l.total());
    w.SetCount(0, uint32_t(extras.report_json.size()));
    w.Put(lay.text, std::span<const char>(extras.report_json.data(), extras.report_json.size()));
    sections.push_back(std::move(w));
  }
  *bytes = Assemble(sections);
  return Status::Ok();
}

// ---------------------------------------------------------------- reading

namespace {

uint32_t GetU32(const std::byte* p) {
  uint32_t v;
  std::memcpy(&v, p, 4);
  return v;
}
uint64_t GetU64(const std::byte* p) {
  uint64_t v;
  std::memcpy(&v, p, 8);
  return v;
}

struct SectionBytes {
  const std::byte* data = nullptr;
  size_t size = 0;
  uint32_t Count(int index) const { return GetU32(data + 4 * index); }
  template <typename T>
  std::span<const T> Array(const ArrayRef& ref) const {
    // In bounds (checked against the layout's data end) and aligned (64-byte
    // section starts and array offsets; the buffer itself is 64-aligned). An
    // empty array's place may lie past a section cut at its last bytes.
    if (ref.bytes == 0) return {};
    return std::span<const T>(reinterpret_cast<const T*>(data + ref.offset), ref.bytes / sizeof(T));
  }
};

// A section holds its arrays and nothing else: its size runs from the end
// of its last bytes to the next multiple of 64 (the writer's size, an empty
// last array's place included, or less), and every byte no array holds,
// between the arrays and after the last, is zero.
Status CheckFits(const char* what, const SectionLayout& layout, const SectionBytes& s) {
  if (s.size < layout.data_end())
    return Status::Error(std::string(what) + " section is " + std::to_string(s.size) + " bytes, its counts need " +
                         std::to_string(layout.data_end()));
  if (s.size > AlignUp(layout.data_end()))
    return Status::Error(std::string(what) + " section is " + std::to_string(s.size) + " bytes, its counts fill " +
                         std::to_string(layout.data_end()) + ": bytes after its arrays");
  auto zero = [&](size_t begin, size_t end) {
    return std::all_of(s.data + begin, s.data + end, [](std::byte b) { return b == std::byte{0}; });
  };
  size_t cursor = kSectionHeaderBytes;  // the count header is checked on its own
  bool padding_zero = true;
  for (const ArrayRef& array : layout.arrays()) {
    if (array.bytes == 0) continue;
    padding_zero = padding_zero && zero(cursor, array.offset);
    cursor = array.offset + array.bytes;
  }
  if (!padding_zero || !zero(cursor, s.size))
    return Status::Error(std::string(what) + " section's padding is not zero (corrupted)");
  return Status::Ok();
}

Status CheckCount(const char* what, uint64_t value, uint64_t limit) {
  if (value <= limit) return Status::Ok();
  return Status::Error(std::string(what) + " is " + std::to_string(value) + ", limit " + std::to_string(limit));
}

// Sections may not overlap, and the bytes no section covers (alignment
// padding) must be zero: with the checksums, every byte of the file is
// checked, so a bit flip anywhere is caught.
Status CheckSectionsTileTheFile(std::span<const std::byte> bytes, size_t table_end,
                                std::vector<RigFileSection> sections) {
  std::sort(sections.begin(), sections.end(),
            [](const RigFileSection& a, const RigFileSection& b) { return a.offset < b.offset; });
  size_t cursor = table_end;
  auto zero_up_to = [&](size_t end) {
    for (; cursor < end; ++cursor)
      if (bytes[cursor] != std::byte{0}) return false;
    return true;
  };
  for (const RigFileSection& s : sections) {
    if (s.offset < cursor) return Status::Error("rig file sections overlap");
    if (!zero_up_to(s.offset)) return Status::Error("rig file padding is not zero (corrupted)");
    cursor = s.offset + s.size;
  }
  if (!zero_up_to(bytes.size())) return Status::Error("rig file padding is not zero (corrupted)");
  return Status::Ok();
}


// The sections this reader knows, by tag (null data: absent).
struct KnownSections {
  SectionBytes skel, geom, wght, ffd, names, report, triangles, tangents;

  SectionBytes* Slot(uint32_t tag) {
    if (tag == kTagSkeleton) return &skel;
    if (tag == kTagGeometry) return &geom;
    if (tag == kTagWeights) return &wght;
    if (tag == kTagFfd) return &ffd;
    if (tag == kTagNames) return &names;
    if (tag == kTagReport) return &report;
    if (tag == kTagTriangles) return &triangles;
    if (tag == kTagTangents) return &tangents;
    return nullptr;
  }
};

// The section table after the header (`count` entries ending at
// `table_end`): each entry's flags, place and checksum, the known sections'
// bytes in `known`, every entry in `sections`. Unknown optional sections are
// skipped; an unknown required one is refused.
Status ReadSectionTable(std::span<const std::byte> bytes, uint32_t count, size_t table_end, KnownSections* known,
                        std::vector<RigFileSection>* sections) {
  const std::byte* base = bytes.data();
  const size_t size = bytes.size();
  sections->clear();
  for (uint32_t i = 0; i < count; ++i) {
    const std::byte* e = base + kHeaderBytes + kSectionEntryBytes * i;
    const uint32_t tag = GetU32(e);
    const bool required = (GetU32(e + 4) & kRequiredFlag) != 0;
    if ((GetU32(e + 4) & ~kRequiredFlag) != 0 || GetU32(e + 28) != 0)
      return Status::Error("rig file section " + TagText(tag) + " has unknown flag bits or a non-zero reserved field");
    const uint64_t offset = GetU64(e + 8), length = GetU64(e + 16);
    const std::string name = "rig file section " + TagText(tag);
    if (offset % kRigFileAlignment != 0 || offset < table_end || offset > size || length > size - offset)
      return Status::Error(name + " lies outside the file or is misaligned");
    if (GetU32(e + 24) != Crc32(base + offset, length))
      return Status::Error(name + " checksum mismatch (corrupted)");
    SectionBytes* slot = known->Slot(tag);
    sections->push_back({TagText(tag), required, offset, length, slot != nullptr});
    if (slot == nullptr) {
      // A newer writer's addition: skip it if optional, refuse if required.
      if (required) return Status::Error(name + " is required but unknown to this reader (a newer rig file?)");
      continue;
    }
    if (slot->data != nullptr) return Status::Error(name + " appears twice");
    if (length < kSectionHeaderBytes) return Status::Error(name + " is shorter than its header");
    *slot = SectionBytes{base + offset, size_t(length)};
    // The count header's unused words are zero (docs/rig-file.md).
    const int used = tag == kTagWeights || tag == kTagFfd                                    ? 4
                     : tag == kTagReport || tag == kTagTriangles || tag == kTagTangents ? 1
                                                                                         : 2;
    for (int k = used; k < int(kSectionHeaderBytes / 4); ++k)
      if (slot->Count(k) != 0) return Status::Error(name + " count header has a non-zero reserved word");
  }
  return Status::Ok();
}

Status ReadSkeleton(const SectionBytes& skel, runtime::Rig* rig) {
  const uint32_t J = skel.Count(0);
  SKINFFD_RETURN_IF_ERROR(CheckCount("joint count", J, runtime::kMaxJoints));
  if (skel.Count(1) != kRotationOrderXyz) return Status::Error("rig file rotation order is not XYZ");
  SkeletonLayout lay(J);
  SKINFFD_RETURN_IF_ERROR(CheckFits("SKEL", lay.l, skel));
  rig->skeleton.joint_count = J;
  rig->skeleton.parents = skel.Array<int32_t>(lay.parents);
  rig->skeleton.rest_translations = skel.Array<float>(lay.translations);
  rig->skeleton.rest_rotations = skel.Array<float>(lay.rotations);
  rig->skeleton.rest_scales = skel.Array<float>(lay.scales);
  rig->skeleton.parent_offsets = skel.Array<Affine3f>(lay.parent_offsets);
  rig->skeleton.inverse_bind = skel.Array<Affine3f>(lay.inverse_bind);
  return Status::Ok();
}

Status ReadGeometry(const SectionBytes& geom, runtime::Rig* rig) {
  const uint32_t V = geom.Count(0);
  SKINFFD_RETURN_IF_ERROR(CheckCount("vertex count", V, runtime::kMaxVertices));
  if (geom.Count(1) > 1) return Status::Error("GEOM section normals flag is not 0 or 1");
  GeometryLayout lay(V, geom.Count(1) == 1);
  SKINFFD_RETURN_IF_ERROR(CheckFits("GEOM", lay.l, geom));
  rig->vertex_count = V;
  rig->rest_positions = geom.Array<float>(lay.positions);
  rig->rest_normals = geom.Array<float>(lay.normals);
  return Status::Ok();
}

// After ReadGeometry (the vertex count).
Status ReadTangents(const SectionBytes& tangents, runtime::Rig* rig) {
  if (tangents.Count(0) != rig->vertex_count) return Status::Error("TANG section vertex count differs from GEOM's");
  TangentsLayout lay(rig->vertex_count);
  SKINFFD_RETURN_IF_ERROR(CheckFits("TANG", lay.l, tangents));
  rig->rest_tangents = tangents.Array<float>(lay.tangents);
  return Status::Ok();
}

// After ReadGeometry (the vertex count).
Status ReadWeights(const SectionBytes& wght, runtime::Rig* rig) {
  const uint32_t V = wght.Count(0), K = wght.Count(1);
  if (V != rig->vertex_count) return Status::Error("WGHT section vertex count differs from GEOM's");
  SKINFFD_RETURN_IF_ERROR(CheckCount("influences per vertex", K, runtime::kMaxInfluences));
  const uint32_t weight_format = wght.Count(2), index_format = wght.Count(3);
  if (weight_format != kWeightFormatUnorm16)
    return Status::Error("WGHT section uses unknown weight encoding " + std::to_string(weight_format) +
                         " (1 = unorm16)");
  if (index_format != kIndexFormatU8 && index_format != kIndexFormatU16)
    return Status::Error("WGHT section uses unknown joint index encoding " + std::to_string(index_format) +
                         " (1 = u8, 2 = u16)");
  const bool u8 = index_format == kIndexFormatU8;
  WeightsLayout lay(size_t(V) * K, u8 ? 1 : 2);
  SKINFFD_RETURN_IF_ERROR(CheckFits("WGHT", lay.l, wght));
  rig->weights.influences = K;
  if (u8) rig->weights.joints8 = wght.Array<uint8_t>(lay.joints);
  else rig->weights.joints = wght.Array<uint16_t>(lay.joints);
  rig->weights.weights = wght.Array<uint16_t>(lay.weights);
  return Status::Ok();
}

Status ReadFfd(const SectionBytes& ffd, runtime::Rig* rig) {
  const uint32_t L = ffd.Count(0), D = ffd.Count(1), C = ffd.Count(2), N = ffd.Count(3);
  SKINFFD_RETURN_IF_ERROR(CheckCount("lattice count", L, runtime::kMaxLattices));
  SKINFFD_RETURN_IF_ERROR(CheckCount("driver count", D, runtime::kMaxDrivers));
  // Coefficients and keys are checked exactly by ValidateRig; bound them
  // first so the layout arithmetic cannot overflow.
  SKINFFD_RETURN_IF_ERROR(CheckCount("coefficient count", C, uint64_t(ffd.size) / 4));
  SKINFFD_RETURN_IF_ERROR(CheckCount("driver key count", N, uint64_t(ffd.size) / 4));
  FfdLayout lay(L, D, C, N);
  SKINFFD_RETURN_IF_ERROR(CheckFits("FFDL", lay.l, ffd));
  rig->lattices = ffd.Array<Lattice>(lay.lattices);
  rig->drivers = ffd.Array<Driver>(lay.drivers);
  rig->coefficients = ffd.Array<float>(lay.coefficients);
  rig->driver_keys = ffd.Array<float>(lay.keys);
  return Status::Ok();
}

// The joint names and their skin indices, for a skeleton of J joints.
Status ReadNames(const SectionBytes& names, uint32_t J, RigFileExtras* extras) {
  const uint32_t text_bytes = names.Count(1);
  if (names.Count(0) != J) return Status::Error("NAME section joint count differs from SKEL's");
  SKINFFD_RETURN_IF_ERROR(CheckCount("NAME text size", text_bytes, names.size));
  NamesLayout lay(J, text_bytes);
  SKINFFD_RETURN_IF_ERROR(CheckFits("NAME", lay.l, names));
  const auto skin = names.Array<uint32_t>(lay.skin_indices);
  const auto offsets = names.Array<uint32_t>(lay.offsets);
  const auto text = names.Array<char>(lay.text);
  for (uint32_t j = 0; j < J; ++j) {
    if (offsets[j] > offsets[j + 1] || offsets[j + 1] > text_bytes)
      return Status::Error("NAME section offsets are out of order or out of range");
    extras->joint_names.emplace_back(text.data() + offsets[j], offsets[j + 1] - offsets[j]);
    extras->skin_indices.push_back(skin[j]);
  }
  return Status::Ok();
}

Status ReadReport(const SectionBytes& report, RigFileExtras* extras) {
  const uint32_t text_bytes = report.Count(0);
  SKINFFD_RETURN_IF_ERROR(CheckCount("RPRT text size", text_bytes, report.size));
  TextLayout lay(text_bytes);
  SKINFFD_RETURN_IF_ERROR(CheckFits("RPRT", lay.l, report));
  extras->report_json.assign(report.Array<char>(lay.text).data(), text_bytes);
  return Status::Ok();
}

// The triangles' indices, each a vertex of the V the rig has.
Status ReadTriangles(const SectionBytes& triangles, uint32_t V, RigFileExtras* extras) {
  const uint32_t T = triangles.Count(0);
  SKINFFD_RETURN_IF_ERROR(CheckCount("triangle count", T, kMaxTriangles));
  TrianglesLayout lay(T);
  SKINFFD_RETURN_IF_ERROR(CheckFits("TRIS", lay.l, triangles));
  const auto indices = triangles.Array<uint32_t>(lay.indices);
  for (uint32_t i : indices)
    if (i >= V)
      return Status::Error("TRIS section index " + std::to_string(i) + " is not a vertex (the rig has " +
                           std::to_string(V) + ")");
  extras->triangles.assign(indices.begin(), indices.end());
  return Status::Ok();
}
}  // namespace

void RigFile::AlignedFree::operator()(std::byte* p) const {
  ::operator delete[](p, std::align_val_t(kRigFileAlignment));
}

Status RigFile::Load(const std::string& path, RigFile* out) {
  // The header first: a file that is not a rig (or whose header disagrees
  // with its size) is refused before its bytes are read, and a rig is read
  // once, straight into the aligned storage it is parsed in.
  char head[kHeaderBytes] = {};
  uint64_t size = 0;
  SKINFFD_RETURN_IF_ERROR(ReadFile(
      path,
      [&](uint64_t file_size, char** buffer) {
        size = file_size;
        *buffer = head;
        return Status::Ok();
      },
      kHeaderBytes));
  if (size >= 8 && std::memcmp(head, kMagic, 8) != 0)
    return Status::Error(path + ": not a rig file (wrong magic number)");
  if (size >= kHeaderBytes &&
      GetU32(reinterpret_cast<const std::byte*>(head) + 60) != Crc32(reinterpret_cast<const std::byte*>(head), 60))
    return Status::Error(path + ": rig file header checksum mismatch (corrupted)");
  if (size >= kHeaderBytes && GetU64(reinterpret_cast<const std::byte*>(head) + 16) != size)
    return Status::Error(path + ": rig file is " + std::to_string(size) + " bytes but its header says " +
                         std::to_string(GetU64(reinterpret_cast<const std::byte*>(head) + 16)) +
                         " (truncated or padded)");
  RigFile file;
  SKINFFD_RETURN_IF_ERROR(ReadFile(path, [&](uint64_t file_size, char** buffer) {
    if (file_size != size) return Status::Error(path + ": changed while being read");
    try {
      file.storage_.reset(static_cast<std::byte*>(
          ::operator new[](std::max<size_t>(size_t(file_size), 1), std::align_val_t(kRigFileAlignment))));
    } catch (const std::bad_alloc&) {
      return Status::Error(path + ": file too large to read (" + std::to_string(file_size) + " bytes)");
    }
    *buffer = reinterpret_cast<char*>(file.storage_.get());
    return Status::Ok();
  }));
  SKINFFD_RETURN_IF_ERROR(file.Parse(std::span<const std::byte>(file.storage_.get(), size_t(size))).WithContext(path));
  *out = std::move(file);
  return Status::Ok();
}

Status RigFile::LoadFromMemory(std::span<const std::byte> bytes, RigFile* out) {
  RigFile file;
  const size_t capacity = std::max<size_t>(bytes.size(), 1);
  try {  // a Status, as Load gives, not an exception through the engine
    file.storage_.reset(static_cast<std::byte*>(::operator new[](capacity, std::align_val_t(kRigFileAlignment))));
  } catch (const std::bad_alloc&) {
    return Status::Error("rig file bytes: out of memory copying " + std::to_string(bytes.size()) + " bytes");
  }
  if (!bytes.empty()) std::memcpy(file.storage_.get(), bytes.data(), bytes.size());
  SKINFFD_RETURN_IF_ERROR(file.Parse(std::span<const std::byte>(file.storage_.get(), bytes.size())));
  *out = std::move(file);
  return Status::Ok();
}

Status RigFile::ParseInPlace(std::span<const std::byte> bytes, RigFile* out) {
  if (reinterpret_cast<uintptr_t>(bytes.data()) % kRigFileAlignment != 0)
    return Status::Error("rig file bytes are not 64-byte aligned; use LoadFromMemory");
  RigFile file;
  SKINFFD_RETURN_IF_ERROR(file.Parse(bytes));
  *out = std::move(file);
  return Status::Ok();
}

Status RigFile::Parse(std::span<const std::byte> bytes) {
  const std::byte* base = bytes.data();
  const size_t size = bytes.size();
  if (size < kHeaderBytes)
    return Status::Error("not a rig file: " + std::to_string(size) + " bytes, shorter than the header");
  if (std::memcmp(base, kMagic, 8) != 0) return Status::Error("not a rig file (wrong magic number)");
  if (GetU32(base + 60) != Crc32(base, 60)) return Status::Error("rig file header checksum mismatch (corrupted)");
  uint16_t version[2];
  std::memcpy(version, base + 8, 4);
  if (version[0] != kRigFileVersionMajor)
    return Status::Error("rig file version " + std::to_string(version[0]) + "." + std::to_string(version[1]) +
                         " is not supported (this reader reads version " + std::to_string(kRigFileVersionMajor) +
                         ".x)");
  version_minor_ = version[1];
  if (GetU32(base + 12) != kHeaderBytes) return Status::Error("rig file header size is not 64");
  // Reserved bytes are zero: a later version that uses them says so with a
  // required section, never by a value this reader would misread.
  for (size_t i = 32; i < 60; ++i)
    if (base[i] != std::byte{0}) return Status::Error("rig file header reserved bytes are not zero");
  file_size_ = GetU64(base + 16);
  if (file_size_ != size)
    return Status::Error("rig file is " + std::to_string(size) + " bytes but its header says " +
                         std::to_string(file_size_) + " (truncated or padded)");
  const uint32_t section_count = GetU32(base + 24);
  SKINFFD_RETURN_IF_ERROR(CheckCount("rig file section count", section_count, kMaxSections));
  const size_t table_end = kHeaderBytes + kSectionEntryBytes * size_t(section_count);
  if (table_end > size) return Status::Error("rig file section table runs past the end of the file");
  if (GetU32(base + 28) != Crc32(base + kHeaderBytes, table_end - kHeaderBytes))
    return Status::Error("rig file section table checksum mismatch (corrupted)");

  KnownSections s;
  SKINFFD_RETURN_IF_ERROR(ReadSectionTable(bytes, section_count, table_end, &s, &sections_));
  SKINFFD_RETURN_IF_ERROR(CheckSectionsTileTheFile(bytes, table_end, sections_));
  if (s.skel.data == nullptr || s.geom.data == nullptr || s.wght.data == nullptr)
    return Status::Error("rig file lacks a required section (SKEL, GEOM and WGHT are required)");

  runtime::Rig rig;
  SKINFFD_RETURN_IF_ERROR(ReadSkeleton(s.skel, &rig));
  SKINFFD_RETURN_IF_ERROR(ReadGeometry(s.geom, &rig));
  if (s.tangents.data != nullptr) SKINFFD_RETURN_IF_ERROR(ReadTangents(s.tangents, &rig));
  SKINFFD_RETURN_IF_ERROR(ReadWeights(s.wght, &rig));
  if (s.ffd.data != nullptr) SKINFFD_RETURN_IF_ERROR(ReadFfd(s.ffd, &rig));
  SKINFFD_RETURN_IF_ERROR(runtime::ValidateRig(rig).WithContext("rig file content"));

  extras_ = RigFileExtras{};
  if (s.names.data != nullptr) SKINFFD_RETURN_IF_ERROR(ReadNames(s.names, rig.skeleton.joint_count, &extras_));
  if (s.report.data != nullptr) SKINFFD_RETURN_IF_ERROR(ReadReport(s.report, &extras_));
  if (s.triangles.data != nullptr) SKINFFD_RETURN_IF_ERROR(ReadTriangles(s.triangles, rig.vertex_count, &extras_));
  rig_ = rig;
  return Status::Ok();
}

}  // namespace skinffd::formats
