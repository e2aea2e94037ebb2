// granular command — running the project's Python scripts (figures) and
// finding the files installed beside the command.
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

#include "commands.hpp"

namespace granular::cli {

namespace fs = std::filesystem;

int start_process(const std::vector<std::string>& args, const std::string& log) {
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  std::cout.flush();
  std::cerr.flush();
  std::fflush(stdout);
  std::fflush(stderr);
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error("cannot start " + args.at(0));
  if (pid == 0) {
    if (!log.empty()) {
      const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (fd >= 0) {
        dup2(fd, 1);
        dup2(fd, 2);
        close(fd);
      }
    }
    execv(argv[0], argv.data());
    _exit(127);
  }
  return static_cast<int>(pid);
}

int wait_process(int pid) {
  int status = 0;
  while (waitpid(static_cast<pid_t>(pid), &status, 0) < 0) {
    if (errno != EINTR) throw std::runtime_error("waiting for process " + std::to_string(pid) + " failed");
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

int wait_any_process(int& code) {
  int status = 0;
  pid_t pid;
  while ((pid = waitpid(-1, &status, 0)) < 0) {
    if (errno != EINTR) throw std::runtime_error("waiting for a child process failed");
  }
  code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return static_cast<int>(pid);
}

int spawn_process(const std::vector<std::string>& args, const std::string& log) {
  return wait_process(start_process(args, log));
}

std::string find_installed_file(const std::string& name, const std::string& source_tree_dir) {
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  std::vector<fs::path> candidates;
  if (!ec) candidates.push_back(self.parent_path().parent_path() / "share" / "granular" / name);
  if (!source_tree_dir.empty()) candidates.push_back(fs::path(source_tree_dir) / name);
  for (const fs::path& c : candidates) {
    if (fs::is_regular_file(c, ec)) return c.string();
  }
  std::string looked;
  for (const fs::path& c : candidates) looked += (looked.empty() ? "" : ", ") + c.string();
  throw std::runtime_error("cannot find " + name + " (looked in " + looked + ")");
}

}  // namespace granular::cli
