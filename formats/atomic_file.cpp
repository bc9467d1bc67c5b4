// SPDX-License-Identifier: MIT
#include "formats/atomic_file.h"

#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <algorithm>
#include <filesystem>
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

Status WriteRigFile(const std::string& path, const runtime::Rig& rig, const RigFileExtras& extras) {
  std::string bytes;
  SKINFFD_RETURN_IF_ERROR(SerializeRig(rig, extras, &bytes).WithContext(path));
  return WriteFileAtomically(path, bytes);
}

}  // namespace skinffd::formats
