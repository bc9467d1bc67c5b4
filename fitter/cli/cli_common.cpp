// SPDX-License-Identifier: MIT
#include "fitter/cli/cli_common.h"

#include <pthread.h>
#include <sys/auxv.h>
#include <sys/ioctl.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <string_view>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <omp.h>

#include "formats/example_manifest.h"

namespace skinffd::cli {

namespace {
thread_local std::string last_failure;
bool status_line_showing = false;
}  // namespace

int Fail(const Status& status) {
  EndProgress();
  last_failure = status.message();
  std::fprintf(stderr, "skinffd: error: %s\n", status.message().c_str());
  return 1;
}

const std::string& LastFailure() { return last_failure; }

void SetUpProcessForFitting(char** argv, bool fitting) {
  rlimit limit{};
  const bool address_space_limited = getrlimit(RLIMIT_AS, &limit) == 0 && limit.rlim_cur != RLIM_INFINITY;
  // Once only, and never for a program run with privileges (glibc drops
  // such a process's tunables, so it would re-execute without end).
  static constexpr char kSentinel[] = "SKINFFD_PROCESS_SET_UP";
  const bool again = std::getenv(kSentinel) != nullptr;
  bool changed = false;
  if (!again && getauxval(AT_SECURE) == 0) {
    if (address_space_limited) {
      if (std::getenv("OPENBLAS_NUM_THREADS") == nullptr) changed = setenv("OPENBLAS_NUM_THREADS", "1", 1) == 0;
    } else if (fitting) {
#if defined(__GLIBC__)
      // Added to the caller's tunables; a hugetlb setting of theirs stands.
      const char* tunables = std::getenv("GLIBC_TUNABLES");
      if (tunables == nullptr || std::strstr(tunables, "glibc.malloc.hugetlb") == nullptr) {
        const std::string wanted = (tunables != nullptr && *tunables != '\0' ? std::string(tunables) + ":" : std::string()) +
                                   "glibc.malloc.hugetlb=1";
        changed = setenv("GLIBC_TUNABLES", wanted.c_str(), 1) == 0;
      }
#endif
    }
  }
  if (changed && setenv(kSentinel, "1", 1) == 0) execv("/proc/self/exe", argv);  // returns only on failure
  unsetenv(kSentinel);  // not passed on to what this process starts
#if defined(__GLIBC__)
  mallopt(M_MMAP_THRESHOLD, 1 << 30);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  if (fitting && !address_space_limited) mallopt(M_TOP_PAD, 64 << 20);
#endif
}

std::vector<std::string> InputsOf(const formats::ExampleSet& set) {
  std::vector<std::string> inputs = {set.manifest_path, set.rest.source};
  inputs.insert(inputs.end(), set.rest.resources.begin(), set.rest.resources.end());
  for (const auto* list : {&set.examples, &set.holdout})
    for (const formats::Example& ex : *list) inputs.push_back(ex.mesh_path);
  return inputs;
}

void Progress(const std::string& text) {
  static const bool terminal = isatty(STDERR_FILENO) == 1 && std::getenv("TERM") != nullptr &&
                               std::string_view(std::getenv("TERM")) != "dumb";
  if (!terminal) {
    std::fprintf(stderr, "skinffd: %s\n", text.c_str());
    return;
  }
  static const auto start = std::chrono::steady_clock::now();
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  winsize size{};
  const size_t width = ioctl(STDERR_FILENO, TIOCGWINSZ, &size) == 0 && size.ws_col > 20 ? size.ws_col : 80;
  char head[48];
  std::snprintf(head, sizeof head, "skinffd: [%.1f s] ", seconds);
  std::string line = head + text;
  std::replace(line.begin(), line.end(), '\n', ' ');
  if (line.size() >= width) line = line.substr(0, width - 4) + "...";
  std::fprintf(stderr, "\r\033[K%s", line.c_str());  // carriage return, clear to the end of the line
  std::fflush(stderr);
  status_line_showing = true;
}

void EndProgress() {
  if (!status_line_showing) return;
  std::fputs("\r\033[K", stderr);
  std::fflush(stderr);
  status_line_showing = false;
}

void Warn(const std::string& text) {
  EndProgress();
  std::fprintf(stderr, "skinffd: warning: %s\n", text.c_str());
}

Status CheckRigMatchesSet(const formats::RigFile& file, const formats::ExampleSet& set) {
  const runtime::Rig& rig = file.rig();
  if (rig.vertex_count != set.rest.vertex_count())
    return Status::Error("the rig has " + std::to_string(rig.vertex_count) + " vertices, the example set's rest mesh " +
                         std::to_string(set.rest.vertex_count()));
  if (rig.skeleton.joint_count != set.rest.joint_count())
    return Status::Error("the rig has " + std::to_string(rig.skeleton.joint_count) + " joints, the example set " +
                         std::to_string(set.rest.joint_count()));
  const auto& names = file.extras().joint_names;
  for (uint32_t j = 0; j < names.size(); ++j)
    if (names[j] != set.rest.joints[j].name)
      return Status::Error("rig joint " + std::to_string(j) + " is '" + names[j] + "', the example set's is '" +
                           set.rest.joints[j].name + "'");
  return Status::Ok();
}

namespace {


// The long flags of `app` and its subcommands (the parsed ones only, when
// one was parsed: a misspelled fit flag is matched against fit's).
void LongFlags(const CLI::App& app, std::set<std::string>* flags) {
  for (const CLI::Option* option : app.get_options())
    for (const std::string& name : option->get_lnames()) flags->insert("--" + name);
  std::vector<const CLI::App*> subcommands;
  for (const CLI::App* sub : app.get_subcommands({})) subcommands.push_back(sub);
  std::vector<const CLI::App*> parsed;
  for (const CLI::App* sub : subcommands)
    if (sub->parsed()) parsed.push_back(sub);
  for (const CLI::App* sub : parsed.empty() ? subcommands : parsed) LongFlags(*sub, flags);
}

}  // namespace

int ParseFailure(const CLI::App& app, const CLI::ParseError& error) {
  if (error.get_exit_code() == static_cast<int>(CLI::ExitCodes::Success)) return app.exit(error);
  std::string message = error.what();
  std::replace(message.begin(), message.end(), '\n', ' ');
  // A flag the parser did not know: the nearest known one, if close.
  std::set<std::string> flags;
  LongFlags(app, &flags);
  std::string suggestion;
  size_t start = 0;
  while ((start = message.find("--", start)) != std::string::npos) {
    size_t end = message.find_first_of(" ,;:=", start);
    if (end == std::string::npos) end = message.size();
    const std::string word = message.substr(start, end - start);
    start = end;
    if (flags.count(word)) continue;
    suggestion = formats::NearestName(word, std::vector<std::string>(flags.begin(), flags.end()));
    if (!suggestion.empty()) break;
  }
  if (!suggestion.empty()) message += " (did you mean " + suggestion + "?)";
  last_failure = message;
  std::fprintf(stderr, "skinffd: error: %s; see --help\n", message.c_str());
  return 1;
}

namespace {
// A finite number >= 0 (zero_allowed) or > 0.
CLI::Validator FiniteValidator(bool zero_allowed) {
  return CLI::Validator(
      [zero_allowed](std::string& text) -> std::string {
        char* end = nullptr;
        const double value = std::strtod(text.c_str(), &end);
        if (end == text.c_str() || *end != '\0' || !std::isfinite(value) || value < 0 || (value == 0 && !zero_allowed))
          return "'" + text + "' is not a finite number " + (zero_allowed ? ">= 0" : "> 0");
        return "";
      },
      zero_allowed ? "FINITE>=0" : "FINITE>0");
}
}  // namespace

const CLI::Validator& FiniteNonNegative() {
  static const CLI::Validator validator = FiniteValidator(true);
  return validator;
}

const CLI::Validator& FinitePositive() {
  static const CLI::Validator validator = FiniteValidator(false);
  return validator;
}

bool& ForceOverwrite() {
  static bool force = false;
  return force;
}

void ReportOutOfMemoryOnTerminate() {
  std::set_terminate([] {
    const char* what = "an unexpected error";
    try {
      if (std::exception_ptr e = std::current_exception()) std::rethrow_exception(e);
    } catch (const std::bad_alloc&) {
      what = "out of memory (the process's memory limit, or the machine's, was reached)";
    } catch (...) {
    }
    std::fprintf(stderr, "skinffd: error: %s\n", what);
    std::fflush(stderr);
    std::_Exit(1);
  });
}

int ThreadsThatStart(int requested) {
  std::vector<pthread_t> started;
  for (int i = 1; i < requested; ++i) {
    pthread_t thread;
    // Default attributes: the stack size OpenMP's own threads get.
    if (pthread_create(&thread, nullptr, [](void*) -> void* { return nullptr; }, nullptr) != 0) break;
    started.push_back(thread);
  }
  for (pthread_t thread : started) pthread_join(thread, nullptr);
  return int(started.size()) + 1;
}

void UseThreads(int requested) {
  const int wanted = requested > 0 ? requested : omp_get_max_threads();
  const int started = ThreadsThatStart(wanted);
  if (started < wanted)
    Warn("only " + std::to_string(started) + " of " + std::to_string(wanted) +
         " threads could be started (memory limit?); running on " + std::to_string(started));
  omp_set_num_threads(started);
}

Status CheckOutputIsNotAnInput(const std::string& output, const std::vector<std::string>& inputs) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::exists(output, ec)) return Status::Ok();
  for (const std::string& input : inputs)
    if (fs::equivalent(output, input, ec))
      return Status::Error(output + ": is an input of this command (" + input +
                           "); writing it would destroy that input: choose another output");
  return Status::Ok();
}

bool SameFile(const std::string& a, const std::string& b) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::exists(a, ec) && fs::exists(b, ec)) return fs::equivalent(a, b, ec);
  return fs::weakly_canonical(a, ec) == fs::weakly_canonical(b, ec);
}

Status CheckOutputFolder(const std::string& output) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path folder = fs::absolute(output, ec).parent_path();
  if (!fs::is_directory(folder, ec))
    return Status::Error(output + ": cannot be written: the folder " + folder.string() + " does not exist");
  return Status::Ok();
}

Status CheckOverwrite(const std::string& output, const std::string& kind, bool force) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::file_status status = fs::status(output, ec);
  if (!fs::exists(status)) return Status::Ok();
  if (fs::is_directory(status)) return Status::Error(output + ": is a directory, not a file to write");
  if (force) return Status::Ok();
  // What the file is, from its first 4 KiB: a rig's magic, glTF's binary
  // magic or a JSON object, an HTML document's doctype or root tag, or OBJ
  // text (every whole line blank, a comment, or an OBJ statement). A file of
  // another kind is replaced only with --force.
  std::string head(4096, '\0');
  std::ifstream in(output, std::ios::binary);
  in.read(head.data(), std::streamsize(head.size()));
  head.resize(size_t(in.gcount()));
  if (head.empty()) return Status::Ok();
  const size_t first = std::min(head.find_first_not_of(" \t\r\n"), head.size());
  const std::string_view text = std::string_view(head).substr(first);
  auto starts_with_nocase = [&](std::string_view prefix) {
    return text.size() >= prefix.size() && std::equal(prefix.begin(), prefix.end(), text.begin(), [](char a, char b) {
             return a == std::tolower(static_cast<unsigned char>(b));
           });
  };
  const bool whole_file = head.size() < 4096;
  auto obj_text = [&] {
    static const std::set<std::string_view> statements = {"v", "vt", "vn", "vp", "f", "l", "p", "o", "g", "s",
                                                          "mtllib", "usemtl"};
    for (size_t begin = 0; begin < head.size();) {
      const size_t end = std::min(head.find('\n', begin), head.size());
      if (end == head.size() && !whole_file) return begin > 0;  // a line cut by the read: judged by those before
      std::string_view line = std::string_view(head).substr(begin, end - begin);
      begin = end + 1;
      const size_t start = line.find_first_not_of(" \t\r");
      if (start == std::string_view::npos || line[start] == '#') continue;
      line = line.substr(start);
      if (!statements.count(line.substr(0, line.find_first_of(" \t\r")))) return false;
    }
    return true;
  };
  bool same_kind = false;
  if (kind == "rig") same_kind = head.size() >= 8 && head.compare(0, 7, "SKFDRIG") == 0;
  else if (kind == "gltf") same_kind = head.compare(0, 4, "glTF") == 0 || text.starts_with('{');
  else if (kind == "json") same_kind = text.starts_with('{');
  else if (kind == "html") same_kind = starts_with_nocase("<!doctype html") || starts_with_nocase("<html");
  else if (kind == "obj") same_kind = obj_text();
  if (same_kind) return Status::Ok();
  const char* what = kind == "rig" ? "a rig" : kind == "gltf" ? "a glTF" : kind == "json" ? "a JSON" : kind == "html" ? "an HTML" : "an OBJ";
  return Status::Error(output + ": exists and is not " + what + " file; not overwriting it (--force to replace it)");
}

}  // namespace skinffd::cli
