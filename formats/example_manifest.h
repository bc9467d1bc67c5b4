// SPDX-License-Identifier: MIT
// The example-set manifest (examples.json, format "skinffd-examples",
// version 1; see shared/data/README.md): the rest glTF, and per example a
// pose and a mesh of deformed positions. Reading resolves joint names,
// converts every pose to Euler angles relative to rest, and checks every
// mesh against the rest vertex count, so the fitter gets consistent input.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "formats/example_set.h"
#include "runtime/status.h"

namespace skinffd::formats {

// Reads the manifest, the rest model and every example and holdout mesh.
// Paths in the manifest are relative to its folder. Errors name the manifest
// (and the mesh or example concerned); `set` is only written on success.
Status ReadExampleSet(const std::string& manifest_path, ExampleSet* set);

// The index in model.joints of a joint named as a manifest names it: its node
// name, or "#k" for entry k of the skin's joints array. A name shared by
// several joints is an error (use "#k").
Status ResolveJointName(const RestModel& model, const std::string& name, uint32_t* joint);

// The name in `names` nearest `word` by edit distance (insertions,
// deletions, substitutions), when at most 2 edits and a third of `word`'s
// length away: the "did you mean" of a misspelt joint, option or command;
// empty when none is that close. Cost O(|word| * total length of names).
std::string NearestName(const std::string& word, const std::vector<std::string>& names);

}  // namespace skinffd::formats
