// SPDX-License-Identifier: MIT
// RegionFfd: a whole character's correctives as one lattice per joint region.
//
// A driver's corrective lives where its joint deforms the mesh: the vertices
// the joint or its parent weights at `FfdSupport::min_weight` or more (the
// flesh the joint bends). Each joint with drivers gets a lattice around its
// region, sized for it, so an elbow's lattice resolves an elbow where one
// lattice around the body would need the whole body's control points at the
// elbow's spacing (and couple every driver with every other through them).
// Vertices outside every region's lattice are never moved.
//
// The regions overlap (a knee's and a hip's share the thigh), so their
// coefficients are coupled through the data term. They are solved by block
// Gauss-Seidel over regions: each region's exact least-squares solve
// (ffd_fit.h) on the examples less every other region's current correction,
// in turn, for `sweeps` rounds or until the example error stops falling: a
// convex quadratic, so the rounds converge to the joint optimum. The first
// round solves every region with a plain configuration; in the second, each
// region's configuration (model, basis, divisions, smoothness) is chosen by
// held-out error on its own residual (ChooseFfd, measured over the vertices
// in its lattice), so selection runs per region and sees its neighbours'
// corrections in place.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "fitter/bake.h"
#include "fitter/ffd_fit.h"
#include "fitter/ffd_selection.h"
#include "formats/example_set.h"

namespace skinffd::fitter {

struct FfdRegion {
  uint32_t joint = 0;
  std::vector<DriverSpec> specs;
  uint32_t vertex_count = 0;  // vertices in the region
  FfdSelection selection;     // the first round's choice
  runtime::Lattice lattice{};
  std::vector<runtime::Driver> drivers;  // coefficient offsets within the region
  std::vector<float> keys;
  FfdRegularization regularization;
  std::vector<double> coefficients;
};

struct RegionFfdOptions {
  uint32_t sweeps = 3;      // Gauss-Seidel rounds over the regions (at least 2 when choosing)
  double tolerance = 1e-3;  // stop when a round lowers the example error by less (relative)
  // The regions' searches' work budget together, in the selection's
  // estimated seconds (FfdSelectionOptions::work_limit_seconds, which the
  // CLI's --search-budget sets for both): each region gets an equal share.
  // Counted, not timed, so the regions choose the same on every machine.
  // Searching to the end (no budget) was measured to gain nothing on the
  // Cesium Man walk's holdout (README, "The search's budget").
  double work_limit_seconds = 20;
};

struct RegionFfd {
  std::vector<FfdRegion> regions;
  uint32_t sweeps_run = 0;
  std::string stopped;  // why the rounds stopped
};

// The regions of `specs` (one per joint with drivers) with their vertices
// (of those flagged in `in_triangle`, VerticesInTriangles; empty: all);
// a joint whose region is empty gets none. Cost O(V*K + D).
std::vector<FfdRegion> MakeRegions(const BakedRig& weighted, std::span<const DriverSpec> specs, double min_weight,
                                   std::span<const uint8_t> in_triangle,
                                   std::vector<std::vector<double>>* region_positions);

// With `specs`: makes their regions (MakeRegions), chooses each region's
// configuration and solves the coefficients by block Gauss-Seidel (see the
// top of this file); `selection` gives every region's search its dimensions
// and limits. With no specs: keeps `fit`'s regions and configurations and
// continues from their coefficients, as refinement does. Cost per round: one
// exact solve per region on its lattice.
Status FitRegionFfd(const formats::ExampleSet& set, const BakedRig& weighted, std::span<const DriverSpec> specs,
                    const FfdSelectionOptions& selection, const RegionFfdOptions& options, const ProgressFn& progress,
                    RegionFfd* fit);

// Bind-space offsets of every vertex in every example (the weight solver's
// rest_offsets), summed over the regions. Cost O(regions * E*V*s).
Status RegionRestOffsets(const formats::ExampleSet& set, const BakedRig& weighted, const RegionFfd& fit,
                         std::vector<double>* offsets);

// Every region's lattice and drivers into the rig (lattice r, coefficients
// in region order).
void BakeRegionFfd(const RegionFfd& fit, BakedRig* rig);

}  // namespace skinffd::fitter
