// What every `skinffd` command shares: turning a Status into one line on
// stderr and an exit code, progress and warning lines, and the check that a
// rig file and an example set describe the same mesh and skeleton.
#pragma once

#include <string>

#include "formats/example_set.h"
#include "formats/rig_file.h"
#include "runtime/status.h"

namespace skinffd::cli {

// Prints "skinffd: error: <message>" and returns the exit code 1.
int Fail(const Status& status);
// "skinffd: <text>" on stderr.
void Progress(const std::string& text);

// Keeps freed memory in the process's heap instead of returning it to the
// system: the fitter allocates and frees many matrices of megabytes, and
// glibc's default maps each afresh, so every one pays its page faults again
// (measured: the default twist-arm fit takes half the time with this).
// A process-wide choice, so the program's, not the libraries'.
void KeepFreedMemoryForReuse();
// "skinffd: warning: <text>" on stderr.
void Warn(const std::string& text);

// Vertex count, joint count and (where the rig has them) joint names agree.
Status CheckRigMatchesSet(const formats::RigFile& file, const formats::ExampleSet& set);

}  // namespace skinffd::cli
