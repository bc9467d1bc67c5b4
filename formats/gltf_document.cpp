#include "formats/gltf_document.h"

#include <algorithm>
#include <cctype>
#include <climits>
#include <cstring>
#include <exception>
#include <filesystem>
#include <vector>

#include "formats/atomic_file.h"

namespace skinffd::formats {

namespace {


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
    while (!error.empty() && error.back() == '\n') error.pop_back();
    return Status::Error(path + ": cannot load glTF: " + (error.empty() ? warning : error));
  }
  return Status::Ok();
}

}  // namespace skinffd::formats
