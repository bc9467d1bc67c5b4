// SPDX-License-Identifier: MIT
#include "formats/file_read.h"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <new>
#include <system_error>

namespace skinffd::formats {

Status ReadFile(const std::string& path, const std::function<Status(uint64_t size, char** buffer)>& buffer_for,
                size_t max_bytes) {
  namespace fs = std::filesystem;
  // The kind is asked first: opening a FIFO would wait for a writer, and a
  // device (/dev/zero) could never end. (A FIFO put in the file's place
  // between the two steps would still block: the standard library cannot
  // open without waiting, nor ask an open stream what it is.)
  std::error_code ec;
  const fs::file_status status = fs::status(path, ec);
  if (ec) return Status::Error(path + ": cannot open: " + ec.message());
  if (fs::is_directory(status)) return Status::Error(path + ": is a directory");
  if (!fs::is_regular_file(status)) return Status::Error(path + ": is not a regular file");
  const uintmax_t size = fs::file_size(path, ec);
  if (ec) return Status::Error(path + ": cannot read size: " + ec.message());
  std::ifstream in(path, std::ios::binary);
  // errno is what the platform's open said (POSIX sets it; the standard
  // does not promise it), so it is only a hint.
  if (!in) return Status::Error(path + ": cannot open: " + (errno != 0 ? std::strerror(errno) : "unreadable"));
  char* buffer = nullptr;
  SKINFFD_RETURN_IF_ERROR(buffer_for(uint64_t(size), &buffer));
  const size_t wanted = size_t(std::min<uintmax_t>(size, max_bytes));
  if (wanted > 0 && !in.read(buffer, std::streamsize(wanted)))
    return Status::Error(path + (in.eof() ? ": read failed: file shrank while being read" : ": read failed"));
  return Status::Ok();
}

Status ReadWholeFile(const std::string& path, std::vector<char>* bytes) {
  return ReadFile(path, [&](uint64_t size, char** buffer) {
    if (size > bytes->max_size()) return Status::Error(path + ": file too large (" + std::to_string(size) + " bytes)");
    try {
      bytes->resize(static_cast<size_t>(size));
    } catch (const std::bad_alloc&) {
      return Status::Error(path + ": file too large to read (" + std::to_string(size) + " bytes)");
    }
    *buffer = bytes->data();
    return Status::Ok();
  });
}

}  // namespace skinffd::formats
