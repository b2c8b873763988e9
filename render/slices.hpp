#pragma once
// Axis-aligned slice planes through the volume (tvz render/view --slice, the viewer's panel): up
// to one plane per axis, each at a position across the box, drawn where a ray crosses it with the
// colour the transfer functions give the field value there (the convex weight of two fields'
// colours, as for the volume) and a user opacity (1: opaque), unlit, composited front to back in
// depth order with the volume's samples. A scene effect like lighting: the ray casters do
// nothing extra when no plane is on (the GLSL caster compiles it in only then, variant SLICES).
//
// Both casters march a ray and, before compositing each sample at distance t (and once at the
// ray's end), composite every plane crossing nearer than t that is still pending
// (SliceCrossings::next_before). Samples that composite nothing (transparent, skipped as empty,
// in unloaded blocks) need no hook, so the order is exact whatever the march skips. A plane sample
// in a block that is not loaded (level 0) shows nothing, like the volume there.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "core/status.hpp"

namespace tvz::render {

struct SlicePlane {
  bool on = false;
  double position = 0.5;  // across the box along the plane's axis: 0 its lower face, 1 its upper
};

struct Slices {
  std::array<SlicePlane, 3> plane;  // x, y, z: the plane x = const, y = const, z = const
  double opacity = 1;               // of every plane, in [0, 1]
  bool any() const { return plane[0].on || plane[1].on || plane[2].on; }
};

// Errors: bad_argument for a position outside [0, 1] or an opacity outside [0, 1] (or NaN).
Status validate_slices(const Slices& s);

// Parses the --slice text: comma-separated AXIS=POS (axis x, y or z, POS in [0, 1]) and
// optionally opacity=A, e.g. "x=0.5,z=0.25,opacity=0.8"; "none" or "" gives no plane.
// Errors: bad_argument naming the bad item.
Result<Slices> parse_slices(const std::string& text);
// The text parse_slices reads back to `s` ("none" when no plane is on; opacity only when < 1).
std::string format_slices(const Slices& s);

// The crossings of one ray with the planes that are on, in voxel units: the ray is ov + t·dv
// (t the world distance), the box [0, top] per axis; crossings within [t_near, t_far], nearest
// first. A ray parallel to a plane does not cross it.
struct SliceCrossings {
  int count = 0, next = 0;      // crossings, and the first not composited yet
  std::array<double, 3> t{};    // distances along the ray, ascending
  std::array<int, 3> axis{};    // each one's axis
  std::array<double, 3> coord{};  // each one's voxel coordinate along its axis
  // The next pending crossing nearer than t_limit (then marked done), or -1.
  int next_before(double t_limit) {
    if (next < count && t[static_cast<size_t>(next)] < t_limit) return next++;
    return -1;
  }
};
SliceCrossings slice_crossings(const Slices& s, const std::array<double, 3>& ov, const std::array<double, 3>& dv,
                               const std::array<double, 3>& top, double t_near, double t_far);

// The blocks (x fastest over the block grid of a dims volume with blocks of B voxels) the planes
// that are on pass through, with the neighbours across a block face within one voxel of the plane
// (interblock reconstruction reads them there); each block once, ascending. The frame planner
// shows these blocks at least at level 1 (the block mean, which costs no payload), so a plane has
// no hole where the transfer function culls a block.
std::vector<int64_t> slice_blocks(const Slices& s, const std::array<int64_t, 3>& dims, int block_size);

}  // namespace tvz::render
