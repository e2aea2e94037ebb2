// granular — replace_file: temporary, checked writes, rename (atomic_file.hpp).
#include "granular/atomic_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

namespace granular {
namespace {

[[noreturn]] void fail(const std::string& path, const std::string& tmp, int errnum, const char* step) {
  std::remove(tmp.c_str());
  throw FileWriteError(path + ": " + error_text(errnum) + " (" + step + " " + tmp + "; " + path + " is unchanged)");
}

// The directory holding `path` ("." for a bare name).
std::string directory_of(const std::string& path) {
  const std::filesystem::path parent = std::filesystem::path(path).parent_path();
  return parent.empty() ? std::string(".") : parent.string();
}

}  // namespace

std::string temporary_path(const std::string& path) { return path + ".tmp"; }

std::string error_text(int errnum) {
  std::string s = std::strerror(errnum);
  if (!s.empty()) s[0] = static_cast<char>(std::tolower(static_cast<unsigned char>(s[0])));
  return s;
}

void replace_file(const std::string& path, std::string_view bytes) {
  const std::string tmp = temporary_path(path);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
  if (fd < 0) {
    const int e = errno;
    // Nothing was created (or what exists under PATH.tmp is not ours to remove).
    throw FileWriteError(path + ": " + error_text(e) + " (creating " + tmp + "; " + path + " is unchanged)");
  }
  const char* p = bytes.data();
  std::size_t left = bytes.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int e = errno;
      ::close(fd);
      fail(path, tmp, e, "writing");
    }
    if (n == 0) {  // no progress and no error: treat as a full device
      ::close(fd);
      fail(path, tmp, ENOSPC, "writing");
    }
    p += n;
    left -= static_cast<std::size_t>(n);
  }
  // Delayed allocation and network file systems report a full disk only here.
  if (::fsync(fd) != 0) {
    const int e = errno;
    ::close(fd);
    fail(path, tmp, e, "syncing");
  }
  if (::close(fd) != 0) fail(path, tmp, errno, "closing");
  if (std::rename(tmp.c_str(), path.c_str()) != 0) fail(path, tmp, errno, "renaming");
  // Make the rename itself durable. The new file is already in place, so a
  // failure here is not reported as a failed write (PATH holds the new bytes).
  const int dir = ::open(directory_of(path).c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir >= 0) {
    ::fsync(dir);
    ::close(dir);
  }
}

}  // namespace granular
