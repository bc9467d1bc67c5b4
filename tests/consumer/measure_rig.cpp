// SPDX-License-Identifier: MIT
// The installed fitter and formats components (find_package(skinffd
// COMPONENTS fitter)): `measure_rig RIG EXAMPLES.json` reads the example set
// (skinffd::formats), loads the rig (skinffd::runtime) and prints the RMSE
// over the examples as fitter::MeasureRigError computes it, in
// `skinffd eval`'s "all example" line format.
#include <cstdio>
#include <memory>

#include <fitter/rig_error.h>
#include <formats/example_manifest.h>
#include <skinffd/formats/rig_file.h>
#include <skinffd/runtime/deformer.h>

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: measure_rig RIG EXAMPLES.json\n");
    return 2;
  }
  skinffd::formats::ExampleSet set;
  skinffd::formats::RigFile file;
  std::unique_ptr<skinffd::runtime::Deformer> deformer;
  skinffd::fitter::RigErrorReport report;
  skinffd::Status s = skinffd::formats::ReadExampleSet(argv[2], &set);
  if (s.ok()) s = skinffd::formats::RigFile::Load(argv[1], &file);
  if (s.ok()) s = skinffd::runtime::Deformer::Create(file.rig(), &deformer);
  if (s.ok()) s = skinffd::fitter::MeasureRigError(*deformer, set.examples, &report);
  if (!s.ok()) {
    std::fprintf(stderr, "measure_rig: %s\n", s.message().c_str());
    return 1;
  }
  std::printf("all example %.6g\n", report.rmse);  // as `skinffd eval` prints it
  return 0;
}
