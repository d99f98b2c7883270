// A C interface to Coal 3 (the pinned `coal` wheel's libcoal.so and headers) for the planner's
// mesh collision model: geometries are built once and then only queried, so the Rust side can
// share them between threads (Coal's collide/distance do not modify their geometries).
//
// Poses cross the boundary as 12 doubles: the rotation row-major, then the translation.
// Every entry point catches C++ exceptions: a failure is a return code, never an unwinding
// through Rust frames.

#include <coal/BVH/BVH_model.h>
#include <coal/collision.h>
#include <coal/distance.h>
#include <coal/shape/geometric_shapes.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <exception>
#include <memory>

struct memmo_coal_geom {
  std::shared_ptr<coal::CollisionGeometry> g;
};

namespace {

void set_err(char* err, size_t n, const char* what) {
  if (err && n) {
    std::snprintf(err, n, "%s", what);
  }
}

coal::Transform3s pose(const double* p) {
  coal::Matrix3s R;
  R << p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8];
  return coal::Transform3s(R, coal::Vec3s(p[9], p[10], p[11]));
}

memmo_coal_geom* wrap(coal::CollisionGeometry* g) {
  g->computeLocalAABB();
  auto* out = new memmo_coal_geom;
  out->g.reset(g);
  return out;
}

}  // namespace

extern "C" {

// A triangle mesh (vertices: nv x 3, triangles: nt x 3 vertex indices) as a BVH of OBBRSS; with
// `convex_hull` its convex hull (qhull) instead. NULL on error, with the reason in `err`.
memmo_coal_geom* memmo_coal_mesh(const double* verts, size_t nv, const uint32_t* tris, size_t nt, int convex_hull, char* err,
                                 size_t errlen) {
  try {
    if (nv < 3 || nt < 1) {
      set_err(err, errlen, "a mesh needs at least 3 vertices and 1 triangle");
      return nullptr;
    }
    coal::MatrixX3s V(static_cast<Eigen::Index>(nv), 3);
    for (size_t i = 0; i < nv; ++i) {
      for (int k = 0; k < 3; ++k) V(static_cast<Eigen::Index>(i), k) = verts[3 * i + k];
    }
    coal::Matrixx3i T(static_cast<Eigen::Index>(nt), 3);
    for (size_t i = 0; i < nt; ++i) {
      for (int k = 0; k < 3; ++k) {
        if (tris[3 * i + k] >= nv) {
          set_err(err, errlen, "a triangle indexes a vertex past the end");
          return nullptr;
        }
        T(static_cast<Eigen::Index>(i), k) = static_cast<coal::Matrixx3i::Scalar>(tris[3 * i + k]);
      }
    }
    if (convex_hull) {
      // straight from the points: a BVH is not needed for the hull
      auto pts = std::make_shared<std::vector<coal::Vec3s>>();
      pts->reserve(nv);
      for (size_t i = 0; i < nv; ++i) pts->emplace_back(verts[3 * i], verts[3 * i + 1], verts[3 * i + 2]);
      coal::ConvexBase* hull = coal::ConvexBase::convexHull(pts, static_cast<unsigned>(nv), false, "Qt");
      if (!hull) {
        set_err(err, errlen, "Coal could not build the convex hull");
        return nullptr;
      }
      return wrap(hull);
    }
    auto* m = new coal::BVHModel<coal::OBBRSS>();
    if (m->beginModel(static_cast<unsigned>(nt), static_cast<unsigned>(nv)) != coal::BVH_OK || m->addVertices(V) != coal::BVH_OK ||
        m->addTriangles(T) != coal::BVH_OK || m->endModel() != coal::BVH_OK) {
      delete m;
      set_err(err, errlen, "Coal refused the mesh (BVH construction failed)");
      return nullptr;
    }
    return wrap(m);
  } catch (const std::exception& e) {
    set_err(err, errlen, e.what());
    return nullptr;
  } catch (...) {
    set_err(err, errlen, "unknown C++ exception");
    return nullptr;
  }
}

// Primitive shapes in Coal's conventions (axis z, centred): kind 0 capsule (a = radius,
// b = length of the core segment), 1 cylinder (radius a, length b), 2 box (side lengths a, b, c),
// 3 sphere (radius a). NULL for another kind.
memmo_coal_geom* memmo_coal_shape(int kind, double a, double b, double c) {
  try {
    switch (kind) {
      case 0:
        return wrap(new coal::Capsule(a, b));
      case 1:
        return wrap(new coal::Cylinder(a, b));
      case 2:
        return wrap(new coal::Box(a, b, c));
      case 3:
        return wrap(new coal::Sphere(a));
      default:
        return nullptr;
    }
  } catch (...) {
    return nullptr;
  }
}

void memmo_coal_free(memmo_coal_geom* g) { delete g; }

// 1 when the two geometries are closer than `margin` (Coal's security margin), 0 when not,
// -1 when Coal failed.
int memmo_coal_collide(const memmo_coal_geom* a, const double* pa, const memmo_coal_geom* b, const double* pb, double margin) {
  try {
    coal::CollisionRequest req(coal::NO_REQUEST, 1);
    req.security_margin = margin;
    coal::CollisionResult res;
    coal::collide(a->g.get(), pose(pa), b->g.get(), pose(pb), req, res);
    return res.isCollision() ? 1 : 0;
  } catch (...) {
    return -1;
  }
}

// The distance between the two geometries (negative: penetration, as Coal reports it);
// NaN when Coal failed.
double memmo_coal_distance(const memmo_coal_geom* a, const double* pa, const memmo_coal_geom* b, const double* pb) {
  try {
    coal::DistanceRequest req;
    coal::DistanceResult res;
    return coal::distance(a->g.get(), pose(pa), b->g.get(), pose(pb), req, res);
  } catch (...) {
    return std::nan("");
  }
}

}  // extern "C"
