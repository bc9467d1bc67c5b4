// SPDX-License-Identifier: MIT
#include "formats/atomic_file.h"

#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <algorithm>
#include <filesystem>
#include <functional>
#include <new>
#include <random>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

namespace skinffd::formats {

namespace {
std::string ErrnoText() { return std::strerror(errno); }
}  // namespace

Status WriteFileAtomically(const std::string& path, std::string_view bytes) {
  std::random_device rd;
  // Beside the target (rename within one file system), named from it while
  // that stays within NAME_MAX (255 bytes); a longer name gets a short one.
  const std::string suffix = ".tmp-" + std::to_string(rd()) + std::to_string(::getpid());
  const std::filesystem::path target(path);
  const std::string name = target.filename().string();
  const std::string tmp = name.size() + suffix.size() <= 255
                              ? path + suffix
                              : (target.parent_path() / (".skinffd" + suffix)).string();
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) return Status::Error(path + ": cannot create temporary file: " + ErrnoText());
  size_t written = 0;
  while (written < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + written, bytes.size() - written);
    if (n <= 0) {
      if (n < 0 && errno == EINTR) continue;
      const std::string why = n < 0 ? ErrnoText() : "no progress (disk full?)";
      ::close(fd);
      ::unlink(tmp.c_str());
      return Status::Error(path + ": write failed: " + why);
    }
    written += static_cast<size_t>(n);
  }
  // fsync so that the rename never exposes a file whose data is not on disk.
  const bool synced = ::fsync(fd) == 0;
  const std::string sync_error = synced ? "" : ErrnoText();
  if (::close(fd) != 0 || !synced) {
    const std::string why = synced ? ErrnoText() : sync_error;
    ::unlink(tmp.c_str());
    return Status::Error(path + ": write failed: " + why);
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = ErrnoText();
    ::unlink(tmp.c_str());
    return Status::Error(path + ": cannot rename temporary file into place: " + why);
  }
  return Status::Ok();
}

Status ReadFile(const std::string& path, const std::function<Status(uint64_t size, char** buffer)>& buffer_for,
                size_t max_bytes) {
  // O_NONBLOCK: opening a FIFO must not wait for a writer; only regular files
  // are read (a FIFO, a device or /dev/zero could block or never end).
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) {
    if (errno == EISDIR) return Status::Error(path + ": is a directory");
    return Status::Error(path + ": cannot open: " + ErrnoText());
  }
  struct FdCloser {
    int fd;
    ~FdCloser() { ::close(fd); }
  } closer{fd};
  struct stat info;
  if (::fstat(fd, &info) != 0) return Status::Error(path + ": cannot read size: " + ErrnoText());
  if (S_ISDIR(info.st_mode)) return Status::Error(path + ": is a directory");
  if (!S_ISREG(info.st_mode)) return Status::Error(path + ": is not a regular file");
  if (info.st_size < 0) return Status::Error(path + ": cannot read size");
  const auto size = static_cast<uint64_t>(info.st_size);
  char* buffer = nullptr;
  SKINFFD_RETURN_IF_ERROR(buffer_for(size, &buffer));
  const size_t wanted = size_t(std::min<uint64_t>(size, max_bytes));
  size_t done = 0;
  while (done < wanted) {
    const ssize_t n = ::read(fd, buffer + done, wanted - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return Status::Error(path + ": read failed: " + ErrnoText());
    if (n == 0) return Status::Error(path + ": read failed: file shrank while being read");
    done += static_cast<size_t>(n);
  }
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
