// SPDX-License-Identifier: MIT
// What every `skinffd` command shares: turning a Status into one line on
// stderr and an exit code, progress and warning lines, and the check that a
// rig file and an example set describe the same mesh and skeleton.
#pragma once

#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "formats/example_set.h"
#include "formats/rig_file.h"
#include "runtime/status.h"

namespace skinffd::cli {

// Prints "skinffd: error: <message>" and returns the exit code 1.
int Fail(const Status& status);
// The message of the last Fail or ParseFailure on this thread (what a
// caller that is not a terminal, the Python binding, raises).
const std::string& LastFailure();
// Progress of work that takes more than a second. On a terminal, one status
// line rewritten in place ("skinffd: [12.3 s] <text>", cut to the terminal's
// width); otherwise (a log, a pipe) "skinffd: <text>" lines.
void Progress(const std::string& text);
// Ends the status line, if one is showing, so that what follows starts on a
// clean line (Fail and Warn call it; call it before printing results).
void EndProgress();

// Sets the process up; call first in main (it may re-execute the program
// once, so before anything else runs). Process-wide choices, so the
// program's, not the libraries'. `fitting`: the command fits (the heap's
// huge pages and padding are for it).
//  - Freed memory stays in the heap instead of going back to the system: the
//    fitter allocates and frees many matrices of megabytes, and glibc's
//    default maps each afresh, so every one pays its page faults again
//    (measured: the default twist-arm fit took half the time with this).
//  - The heap is backed by transparent huge pages where the kernel gives
//    them on request (its `madvise` mode): glibc's tunable
//    glibc.malloc.hugetlb=1, read only at start-up, hence a re-execution
//    with it added to GLIBC_TUNABLES (unless the caller's tunables set it),
//    and the heap grown 64 MiB at a time so that whole huge pages fit. The
//    twist-arm fit touches about 300 MB of fresh memory; in 4 KiB pages
//    that was 80,000 page faults, a sixth of the fit's time on a KVM guest
//    (README, "Fitting speed"). Not under a privileged (AT_SECURE) start,
//    and once: SKINFFD_PROCESS_SET_UP marks the re-executed process.
//  - Under a limit on the address space (ulimit -v) neither the padding nor
//    the huge pages (they reserve address space), and OPENBLAS_NUM_THREADS=1
//    unless it is set: OpenBLAS starts its worker threads when it is loaded,
//    before main, and each retries its 128 MiB buffer allocation forever when
//    the limit leaves no room (measured: under 150 MB the worker spun from
//    the start and the exit hung joining it). The fitter never uses
//    OpenBLAS's threads (one BLAS thread per caller), so nothing is lost.
// Returns once the environment is as wanted (or re-execution failed).
void SetUpProcessForFitting(char** argv, bool fitting);
// "skinffd: warning: <text>" on stderr.
void Warn(const std::string& text);

// The argument parser's error as the one line every other error takes,
// "skinffd: error: ...", with the nearest known flag for a misspelled one;
// --help and --version print as CLI11 does. Returns the exit code (0 for
// help, 1 for an error).
int ParseFailure(const CLI::App& app, const CLI::ParseError& error);

// A number >= 0 that is finite: CLI11's NonNegativeNumber lets "nan" and
// "inf" through.
const CLI::Validator& FiniteNonNegative();
// The same, > 0.
const CLI::Validator& FinitePositive();

// The most threads `--threads` accepts: beyond it each thread's stack alone
// is gigabytes, and no machine this runs on has more cores.
inline constexpr int kMaxThreads = 1024;
// How many of `requested` OpenMP threads can be created now (the process's
// memory limit may not leave room for their stacks): tries them, and
// returns the count that started (at least 1). OpenMP itself aborts the
// process when a thread cannot be created, with no error of ours.
int ThreadsThatStart(int requested);
// Sets OpenMP's thread count to `requested` (0: all cores), or to as many as
// start (ThreadsThatStart), saying so in a warning when fewer.
void UseThreads(int requested);

// --force: replace an existing output that is not of the kind written.
bool& ForceOverwrite();

// Makes an allocation failure that escapes a parallel region (where no
// catch can reach it) end in the one error line and exit code 1 too.
void ReportOutOfMemoryOnTerminate();

// An output that is, or resolves to, one of `inputs` (the same file by
// path, link or hard link) is refused: writing it would destroy an input.
Status CheckOutputIsNotAnInput(const std::string& output, const std::vector<std::string>& inputs);
// Whether two paths name the same file (or would, once written).
bool SameFile(const std::string& a, const std::string& b);
// The folder `output` goes into exists (checked before a long command runs,
// so it does not fail at the end).
Status CheckOutputFolder(const std::string& output);
// An existing file at `output` that does not look like `kind` (its first
// 4 KiB: "rig", "gltf", "obj", "json", "html") is refused unless `force`: a
// mistyped -o must not replace an unrelated file.
Status CheckOverwrite(const std::string& output, const std::string& kind, bool force);

// Every file an example set was read from: what no output may replace.
std::vector<std::string> InputsOf(const formats::ExampleSet& set);

// Vertex count, joint count and (where the rig has them) joint names agree.
Status CheckRigMatchesSet(const formats::RigFile& file, const formats::ExampleSet& set);

}  // namespace skinffd::cli
