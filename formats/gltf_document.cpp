// SPDX-License-Identifier: MIT
#include "formats/gltf_document.h"

#include <algorithm>
#include <cctype>
#include <climits>
#include <cmath>
#include <cstdint>
#include <span>
#include <string>
#include <cstring>
#include <exception>
#include <filesystem>
#include <vector>

#include "formats/file_read.h"
#include "formats/json_text.h"

namespace skinffd::formats {

namespace {

std::string Num(size_t n) { return std::to_string(n); }


template <typename T>
T LoadLittleEndian(const unsigned char* p) {
  T value;
  std::memcpy(&value, p, sizeof value);  // unaligned-safe
  return value;
}

// One component as a double; normalized integers map to [0, 1] (unsigned)
// or [-1, 1] (signed, per the glTF 2.0 specification's max(c / 127, -1)).
double LoadComponent(const unsigned char* p, int component_type, bool normalized) {
  switch (component_type) {
    case kByte: return normalized ? std::max(LoadLittleEndian<int8_t>(p) / 127.0, -1.0) : LoadLittleEndian<int8_t>(p);
    case kShort:
      return normalized ? std::max(LoadLittleEndian<int16_t>(p) / 32767.0, -1.0) : LoadLittleEndian<int16_t>(p);
    case kUnsignedByte: return LoadLittleEndian<uint8_t>(p) / (normalized ? 255.0 : 1.0);
    case kUnsignedShort: return LoadLittleEndian<uint16_t>(p) / (normalized ? 65535.0 : 1.0);
    case kUnsignedInt: return LoadLittleEndian<uint32_t>(p);
    default: return LoadLittleEndian<float>(p);  // kFloat; rules admit nothing else
  }
}

// True if `count` elements of `element_size` bytes, `stride` apart, starting
// at `offset`, lie within `limit` bytes. Written to never overflow.
bool RangeFits(size_t offset, size_t count, size_t stride, size_t element_size, size_t limit) {
  if (offset > limit) return false;
  if (count == 0) return true;
  if (element_size > limit - offset) return false;
  return count - 1 <= (limit - offset - element_size) / stride;
}

// The bytes of buffer view `index`, checked against its buffer.
Status ViewBytes(const tinygltf::Model& gltf, int index, std::span<const unsigned char>* bytes) {
  if (index < 0 || static_cast<size_t>(index) >= gltf.bufferViews.size())
    return Status::Error("bufferView " + std::to_string(index) + " does not exist");
  const tinygltf::BufferView& view = gltf.bufferViews[static_cast<size_t>(index)];
  if (view.buffer < 0 || static_cast<size_t>(view.buffer) >= gltf.buffers.size())
    return Status::Error("bufferView " + std::to_string(index) + " refers to missing buffer " +
                         std::to_string(view.buffer));
  const std::vector<unsigned char>& data = gltf.buffers[static_cast<size_t>(view.buffer)].data;
  if (!RangeFits(view.byteOffset, 1, 1, view.byteLength, data.size()))
    return Status::Error("bufferView " + std::to_string(index) + " (offset " +
                         Num(view.byteOffset) + ", length " + Num(view.byteLength) +
                         ") exceeds its buffer of " + Num(data.size()) + " bytes");
  *bytes = std::span<const unsigned char>(data).subspan(view.byteOffset, view.byteLength);
  return Status::Ok();
}

struct ElementLayout {
  size_t offset = 0;  // of the first element within the view
  size_t stride = 0;  // 0: tightly packed
  int components = 1;
  int component_type = kFloat;
  bool normalized = false;
};

// Checks that `count` elements laid out as `layout` lie within `bytes`.
Status CheckElements(std::span<const unsigned char> bytes, const ElementLayout& layout, size_t count) {
  const size_t component_size = static_cast<size_t>(
      tinygltf::GetComponentSizeInBytes(static_cast<uint32_t>(layout.component_type)));
  const size_t element_size = component_size * static_cast<size_t>(layout.components);
  const size_t stride = layout.stride == 0 ? element_size : layout.stride;
  if (stride < element_size)
    return Status::Error("byteStride " + Num(stride) + " is smaller than an element (" +
                         Num(element_size) + " bytes)");
  if (!RangeFits(layout.offset, count, stride, element_size, bytes.size()))
    return Status::Error(Num(count) + " elements at offset " + Num(layout.offset) + ", stride " +
                         Num(stride) + " exceed the bufferView's " + Num(bytes.size()) + " bytes");
  return Status::Ok();
}

// Decodes `count` elements laid out as `layout` within `bytes` into `out`.
Status ReadElements(std::span<const unsigned char> bytes, const ElementLayout& layout, size_t count,
                    double* out) {
  SKINFFD_RETURN_IF_ERROR(CheckElements(bytes, layout, count));
  const size_t component_size = static_cast<size_t>(
      tinygltf::GetComponentSizeInBytes(static_cast<uint32_t>(layout.component_type)));
  const size_t element_size = component_size * static_cast<size_t>(layout.components);
  const size_t stride = layout.stride == 0 ? element_size : layout.stride;
  for (size_t i = 0; i < count; ++i) {
    const unsigned char* element = bytes.data() + layout.offset + i * stride;
    for (int c = 0; c < layout.components; ++c) {
      const double value = LoadComponent(element + static_cast<size_t>(c) * component_size,
                                         layout.component_type, layout.normalized);
      if (!std::isfinite(value)) return Status::Error("element " + Num(i) + " is not finite");
      *out++ = value;
    }
  }
  return Status::Ok();
}

// Overwrites the elements a sparse accessor substitutes.
Status ApplySparse(const tinygltf::Model& gltf, const tinygltf::Accessor& accessor,
                   std::vector<double>* values) {
  const auto& sparse = accessor.sparse;
  if (sparse.count < 1 || static_cast<size_t>(sparse.count) > accessor.count)
    return Status::Error("sparse count " + std::to_string(sparse.count) + " is not in [1, " +
                         Num(accessor.count) + "]");
  if (sparse.indices.byteOffset < 0 || sparse.values.byteOffset < 0)
    return Status::Error("sparse byteOffset is negative");
  const int index_type = sparse.indices.componentType;
  if (index_type != kUnsignedByte && index_type != kUnsignedShort && index_type != kUnsignedInt)
    return Status::Error("sparse indices have component type " + std::to_string(index_type) +
                         ", expected unsigned byte, short or int");
  const auto count = static_cast<size_t>(sparse.count);

  std::span<const unsigned char> index_bytes, value_bytes;
  std::vector<double> indices(count);
  SKINFFD_RETURN_IF_ERROR(ViewBytes(gltf, sparse.indices.bufferView, &index_bytes));
  SKINFFD_RETURN_IF_ERROR(ReadElements(index_bytes,
                                       {.offset = static_cast<size_t>(sparse.indices.byteOffset),
                                        .component_type = index_type},
                                       count, indices.data())
                              .WithContext("sparse indices"));

  const int components = tinygltf::GetNumComponentsInType(static_cast<uint32_t>(accessor.type));
  std::vector<double> substitutes(count * static_cast<size_t>(components));
  SKINFFD_RETURN_IF_ERROR(ViewBytes(gltf, sparse.values.bufferView, &value_bytes));
  SKINFFD_RETURN_IF_ERROR(ReadElements(value_bytes,
                                       {.offset = static_cast<size_t>(sparse.values.byteOffset),
                                        .components = components,
                                        .component_type = accessor.componentType,
                                        .normalized = accessor.normalized},
                                       count, substitutes.data())
                              .WithContext("sparse values"));

  const auto width = static_cast<size_t>(components);
  for (size_t i = 0; i < count; ++i) {
    const auto index = static_cast<size_t>(indices[i]);
    if (index >= accessor.count)
      return Status::Error("sparse index " + Num(index) + " is out of range (count " +
                           Num(accessor.count) + ")");
    std::copy_n(substitutes.data() + i * width, width, values->data() + index * width);
  }
  return Status::Ok();
}

std::string TypeName(int type) {
  switch (type) {
    case TINYGLTF_TYPE_SCALAR: return "SCALAR";
    case TINYGLTF_TYPE_VEC2: return "VEC2";
    case TINYGLTF_TYPE_VEC3: return "VEC3";
    case TINYGLTF_TYPE_VEC4: return "VEC4";
    case TINYGLTF_TYPE_MAT2: return "MAT2";
    case TINYGLTF_TYPE_MAT3: return "MAT3";
    case TINYGLTF_TYPE_MAT4: return "MAT4";
    default: return "type " + std::to_string(type);
  }
}

Status CheckAccessorFormat(const tinygltf::Accessor& accessor, const AccessorRule& rule) {
  if (accessor.type != rule.type)
    return Status::Error("is " + TypeName(accessor.type) + ", expected " + TypeName(rule.type));
  const int type = accessor.componentType;
  if (std::find(rule.component_types.begin(), rule.component_types.end(), type) ==
      rule.component_types.end())
    return Status::Error("component type " + std::to_string(type) + " is not allowed");
  if (type != kFloat && accessor.normalized != rule.normalized_integers)
    return Status::Error(rule.normalized_integers ? "integer components must be normalized"
                                                  : "components must not be normalized");
  if (accessor.count > rule.max_count)
    return Status::Error("count " + Num(accessor.count) + " exceeds " + std::string(rule.limit) +
                         " (" + Num(rule.max_count) + ")");
  if (accessor.bufferView < 0 && accessor.count > kMaxZeroFilledElements)
    return Status::Error("count " + Num(accessor.count) +
                         " without a bufferView exceeds the limit for zero-filled accessors (" +
                         Num(kMaxZeroFilledElements) + ")");
  return Status::Ok();
}


// Textures play no part in skinning: accept every image without decoding it.
bool SkipImage(tinygltf::Image*, const int, std::string*, std::string*, int, int,
               const unsigned char*, int, void*) {
  return true;
}


// tinygltf's own FileExists opens the file, which blocks on a FIFO.
bool ExternalFileExists(const std::string& path, void*) {
  std::error_code ec;
  return std::filesystem::exists(path, ec);
}

bool ReadExternalFile(std::vector<unsigned char>* out, std::string* error, const std::string& path, void*) {
  std::vector<char> bytes;
  const Status status = ReadWholeFile(path, &bytes);
  if (!status.ok()) {
    if (error != nullptr) *error += status.message() + "\n";
    return false;
  }
  out->assign(bytes.begin(), bytes.end());
  return true;
}

// A GLB's header and chunk headers against the file's size (glTF 2.0, "GLB
// File Format Specification"), before tinygltf sees it: tinygltf 2.7's own
// check of the binary chunk leaves out the chunk's 8-byte header, so a chunk
// cut short by up to 8 bytes was read past the end of the file's bytes.
Status CheckGlbLayout(const std::vector<char>& bytes, const std::string& path) {
  auto u32 = [&](size_t offset) {
    uint32_t v = 0;
    std::memcpy(&v, bytes.data() + offset, 4);
    return v;
  };
  const size_t size = bytes.size();
  if (size < 12) return Status::Error(path + ": GLB header cut short (" + std::to_string(size) + " bytes, 12 needed)");
  if (u32(4) != 2) return Status::Error(path + ": GLB version " + std::to_string(u32(4)) + ", only 2 is read");
  // Bytes after the declared length are ignored, as tinygltf does (a
  // writer's padding); the chunks must fit within it.
  if (u32(8) > size || u32(8) < 12)
    return Status::Error(path + ": the GLB header gives a length of " + std::to_string(u32(8)) + " bytes, the file has " +
                         std::to_string(bytes.size()));
  const size_t size_declared = u32(8);
  size_t offset = 12;
  for (uint32_t index = 0; offset < size_declared; ++index) {
    const std::string chunk = "GLB chunk " + std::to_string(index);
    if (size_declared - offset < 8)
      return Status::Error(path + ": " + chunk + "'s header is cut short at byte " + std::to_string(offset));
    const uint32_t length = u32(offset), type = u32(offset + 4);
    if (length > size_declared - offset - 8)
      return Status::Error(path + ": " + chunk + " says " + std::to_string(length) + " bytes, the file has " +
                           std::to_string(size_declared - offset - 8) + " bytes after its header");
    constexpr uint32_t kJson = 0x4E4F534A;
    if (index == 0 && type != kJson) return Status::Error(path + ": GLB chunk 0 is not the JSON chunk");
    offset += 8 + size_t(length);
  }
  if (offset == 12) return Status::Error(path + ": GLB file without its JSON chunk");
  return Status::Ok();
}

// tinygltf's messages quote a data URI whole (a 300 KB line for a bad
// buffer): each base64 payload is cut to a few characters and its length,
// and the message to 500 characters.
std::string ShortenLoaderMessage(std::string message) {
  auto base64 = [](char c) { return std::isalnum(static_cast<unsigned char>(c)) || c == '+' || c == '/' || c == '='; };
  for (size_t at = message.find("base64,"); at != std::string::npos; at = message.find("base64,", at + 1)) {
    const size_t start = at + 7;
    size_t end = start;
    while (end < message.size() && base64(message[end])) ++end;
    if (end - start > 16)
      message.replace(start + 8, end - start - 8, "... (" + std::to_string(end - start) + " characters)");
  }
  if (message.size() > 500) message = message.substr(0, 500) + "... (" + std::to_string(message.size()) + " characters)";
  return message;
}

}  // namespace

bool HasGlbExtension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  return ext == ".glb";
}

Status LoadGltfDocument(const std::string& path, tinygltf::Model* gltf) {
  std::vector<char> bytes;
  SKINFFD_RETURN_IF_ERROR(ReadWholeFile(path, &bytes));
  if (bytes.size() > UINT_MAX) return Status::Error(path + ": file too large for tinygltf");
  const bool binary = bytes.size() >= 4 && std::memcmp(bytes.data(), "glTF", 4) == 0;
  if (!binary && HasGlbExtension(path))
    return Status::Error(path + ": not a GLB file (no \"glTF\" magic)");
  if (binary) SKINFFD_RETURN_IF_ERROR(CheckGlbLayout(bytes, path));

  // The JSON's depth is bounded before tinygltf parses it (json_text.h): a
  // GLB's JSON chunk, or the whole .gltf.
  std::string_view json(bytes.data(), bytes.size());
  if (binary) {
    uint32_t chunk = 0;
    if (bytes.size() >= 20) std::memcpy(&chunk, bytes.data() + 12, 4);
    json = bytes.size() >= 20 ? json.substr(20, std::min<size_t>(chunk, bytes.size() - 20)) : std::string_view();
  }
  SKINFFD_RETURN_IF_ERROR(CheckJsonDepth(json).WithContext(path));

  tinygltf::TinyGLTF loader;
  loader.SetImageLoader(SkipImage, nullptr);
  // External buffers are read like every other input: regular files only (a
  // FIFO or device named by a "uri" must not block or never end).
  loader.SetFsCallbacks({&ExternalFileExists, &tinygltf::ExpandFilePath, &ReadExternalFile,
                         &tinygltf::WriteWholeFile, nullptr});
  const std::string base_dir = std::filesystem::path(path).parent_path().string();
  const auto length = static_cast<unsigned int>(bytes.size());
  std::string error, warning;
  bool loaded = false;
  try {  // tinygltf reports through `error`, but allocation can still throw
    loaded =
        binary ? loader.LoadBinaryFromMemory(gltf, &error, &warning,
                                             reinterpret_cast<const unsigned char*>(bytes.data()),
                                             length, base_dir)
               : loader.LoadASCIIFromString(gltf, &error, &warning, bytes.data(), length, base_dir);
  } catch (const std::exception& e) {
    error = e.what();
  }
  if (!loaded) {
    std::string message = error.empty() ? warning : error;
    while (!message.empty() && message.back() == '\n') message.pop_back();
    return Status::Error(path + ": cannot load glTF: " + ShortenLoaderMessage(message));
  }
  // An extension the file requires changes what its data means; one that
  // compresses or quantises geometry read as plain accessors gives zeros
  // or garbage. Only extensions confined to what skinning ignores
  // (materials, textures, lights, cameras) are accepted.
  for (const std::string& extension : gltf->extensionsRequired) {
    const bool harmless = extension.rfind("KHR_materials_", 0) == 0 || extension.rfind("KHR_texture_", 0) == 0 ||
                          extension.rfind("EXT_texture_", 0) == 0 || extension == "KHR_lights_punctual";
    if (!harmless)
      return Status::Error(path + ": requires the glTF extension " + extension +
                           ", which skinffd does not read (decompress or dequantise the file first)");
  }
  return Status::Ok();
}

namespace {

std::string PercentDecode(const std::string& uri) {
  std::string out;
  for (size_t i = 0; i < uri.size(); ++i) {
    if (uri[i] == '%' && i + 2 < uri.size() && std::isxdigit(static_cast<unsigned char>(uri[i + 1])) &&
        std::isxdigit(static_cast<unsigned char>(uri[i + 2]))) {
      out += static_cast<char>(std::stoi(uri.substr(i + 1, 2), nullptr, 16));
      i += 2;
    } else {
      out += uri[i];
    }
  }
  return out;
}

}  // namespace

std::vector<std::string> ExternalUris(const tinygltf::Model& gltf) {
  std::vector<std::string> uris;
  auto add = [&](const std::string& uri) {
    if (uri.empty() || uri.rfind("data:", 0) == 0) return;
    std::string decoded = PercentDecode(uri);
    if (std::find(uris.begin(), uris.end(), decoded) == uris.end()) uris.push_back(std::move(decoded));
  };
  for (const tinygltf::Buffer& buffer : gltf.buffers) add(buffer.uri);
  for (const tinygltf::Image& image : gltf.images) add(image.uri);
  return uris;
}

Status DecodeAccessor(const tinygltf::Model& gltf, int index, const AccessorRule& rule,
                      std::vector<double>* values) {
  const std::string context =
      "accessor " + std::to_string(index) + " (" + std::string(rule.what) + ")";
  if (index < 0 || static_cast<size_t>(index) >= gltf.accessors.size())
    return Status::Error(context + " does not exist");
  const tinygltf::Accessor& accessor = gltf.accessors[static_cast<size_t>(index)];
  SKINFFD_RETURN_IF_ERROR(CheckAccessorFormat(accessor, rule).WithContext(context));

  const int components = tinygltf::GetNumComponentsInType(static_cast<uint32_t>(accessor.type));
  std::span<const unsigned char> bytes;
  ElementLayout layout;
  if (accessor.bufferView >= 0) {
    SKINFFD_RETURN_IF_ERROR(ViewBytes(gltf, accessor.bufferView, &bytes).WithContext(context));
    layout = {.offset = accessor.byteOffset,
              .stride = gltf.bufferViews[static_cast<size_t>(accessor.bufferView)].byteStride,
              .components = components,
              .component_type = accessor.componentType,
              .normalized = accessor.normalized};
    // Before allocating: the count is only trusted once its bytes exist.
    SKINFFD_RETURN_IF_ERROR(CheckElements(bytes, layout, accessor.count).WithContext(context));
  }
  values->assign(accessor.count * static_cast<size_t>(components), 0.0);
  if (accessor.bufferView >= 0)
    SKINFFD_RETURN_IF_ERROR(
        ReadElements(bytes, layout, accessor.count, values->data()).WithContext(context));
  if (accessor.sparse.isSparse)
    SKINFFD_RETURN_IF_ERROR(ApplySparse(gltf, accessor, values).WithContext(context));
  return Status::Ok();
}


// Parent node of every node (-1 for roots), from the children lists.
Status NodeParents(const tinygltf::Model& gltf, std::vector<int>* parents) {
  const size_t count = gltf.nodes.size();
  parents->assign(count, -1);
  for (size_t n = 0; n < count; ++n) {
    for (const int child : gltf.nodes[n].children) {
      if (child < 0 || static_cast<size_t>(child) >= count)
        return Status::Error("node " + Num(n) + " has missing child " + std::to_string(child));
      int& parent = (*parents)[static_cast<size_t>(child)];
      if (parent != -1)
        return Status::Error("node " + std::to_string(child) + " has two parents (nodes " +
                             std::to_string(parent) + " and " + Num(n) + ")");
      parent = static_cast<int>(n);
    }
  }
  // In a forest every upward walk ends within `count` steps.
  for (size_t n = 0; n < count; ++n) {
    int node = static_cast<int>(n);
    for (size_t steps = 0; node != -1; ++steps) {
      if (steps > count) return Status::Error("node hierarchy has a cycle through node " + Num(n));
      node = (*parents)[static_cast<size_t>(node)];
    }
  }
  return Status::Ok();
}

}  // namespace skinffd::formats
