//! Coal 3 collision and distance queries on meshes and shapes, through the C++ shim
//! `csrc/coalshim.cpp` (built by `build.rs` against the pinned `coal` wheel).
//!
//! The shim is opened with `dlopen` the first time a [`Geometry`] is made, from the path the
//! build recorded (`$MEMMO_COAL_SHIM` at run time overrides it): only the mesh collision model
//! needs Coal, so a binary that checks capsules never loads it. Geometries are immutable once
//! built and Coal's queries only read them, so a [`Geometry`] is shared between threads.

use crate::error::{PlannerError, Result};
use memmo_dynamics::spatial::Vec3;
use memmo_dynamics::SE3;
use std::ffi::{c_char, c_double, c_int, c_void};
use std::sync::OnceLock;

type MeshFn = unsafe extern "C" fn(*const c_double, usize, *const u32, usize, c_int, *mut c_char, usize) -> *mut c_void;
type ShapeFn = unsafe extern "C" fn(c_int, c_double, c_double, c_double) -> *mut c_void;
type FreeFn = unsafe extern "C" fn(*mut c_void);
type CollideFn = unsafe extern "C" fn(*const c_void, *const c_double, *const c_void, *const c_double, c_double) -> c_int;
type DistanceFn = unsafe extern "C" fn(*const c_void, *const c_double, *const c_void, *const c_double) -> c_double;

struct Api {
    mesh: MeshFn,
    shape: ShapeFn,
    free: FreeFn,
    collide: CollideFn,
    distance: DistanceFn,
    // keeps the functions above mapped for the life of the process
    _lib: libloading::Library,
}

fn load() -> std::result::Result<Api, String> {
    let path = std::env::var_os("MEMMO_COAL_SHIM").unwrap_or_else(|| env!("MEMMO_COAL_SHIM").into());
    let shown = std::path::Path::new(&path).display().to_string();
    // SAFETY: the shim is ours; its initialisers are those of libcoal and its dependencies.
    let lib = unsafe { libloading::Library::new(&path) }
        .map_err(|e| format!("cannot load the Coal shim {shown}: {e} (rebuild memmo after scripts/setup, or use the capsule collision model)"))?;
    // SAFETY: the symbol types are the shim's `extern "C"` signatures.
    unsafe {
        let sym = |name: &str| format!("the Coal shim {shown} lacks {name}");
        let mesh = *lib.get::<MeshFn>(b"memmo_coal_mesh\0").map_err(|_| sym("memmo_coal_mesh"))?;
        let shape = *lib.get::<ShapeFn>(b"memmo_coal_shape\0").map_err(|_| sym("memmo_coal_shape"))?;
        let free = *lib.get::<FreeFn>(b"memmo_coal_free\0").map_err(|_| sym("memmo_coal_free"))?;
        let collide = *lib.get::<CollideFn>(b"memmo_coal_collide\0").map_err(|_| sym("memmo_coal_collide"))?;
        let distance = *lib.get::<DistanceFn>(b"memmo_coal_distance\0").map_err(|_| sym("memmo_coal_distance"))?;
        Ok(Api { mesh, shape, free, collide, distance, _lib: lib })
    }
}

fn api() -> Result<&'static Api> {
    static API: OnceLock<std::result::Result<Api, String>> = OnceLock::new();
    API.get_or_init(load).as_ref().map_err(|e| PlannerError::Coal(e.clone()))
}

/// A Coal collision geometry (a BVH mesh, its convex hull, or a primitive shape).
pub struct Geometry {
    ptr: *mut c_void,
    api: &'static Api,
    /// What it is, for messages.
    kind: &'static str,
}

// SAFETY: the geometry is never modified after construction, and Coal's collide and distance
// only read their geometries (Pinocchio shares them between threads the same way).
unsafe impl Send for Geometry {}
unsafe impl Sync for Geometry {}

impl std::fmt::Debug for Geometry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "coal::{}", self.kind)
    }
}

impl Drop for Geometry {
    fn drop(&mut self) {
        // SAFETY: `ptr` came from the shim and is freed once.
        unsafe { (self.api.free)(self.ptr) }
    }
}

fn pose(m: &SE3) -> [f64; 12] {
    let r = &m.rotation;
    let t = &m.translation;
    [r[(0, 0)], r[(0, 1)], r[(0, 2)], r[(1, 0)], r[(1, 1)], r[(1, 2)], r[(2, 0)], r[(2, 1)], r[(2, 2)], t.x, t.y, t.z]
}

impl Geometry {
    /// A triangle mesh as Coal's BVH of OBBRSS, or with `convex_hull` its convex hull.
    pub fn mesh(vertices: &[Vec3], triangles: &[[u32; 3]], convex_hull: bool) -> Result<Self> {
        let api = api()?;
        let flat: Vec<f64> = vertices.iter().flat_map(|v| [v.x, v.y, v.z]).collect();
        let tris: Vec<u32> = triangles.iter().flatten().copied().collect();
        let mut err = [0 as c_char; 256];
        // SAFETY: the buffers outlive the call and have the lengths passed.
        let ptr = unsafe { (api.mesh)(flat.as_ptr(), vertices.len(), tris.as_ptr(), triangles.len(), convex_hull as c_int, err.as_mut_ptr(), err.len()) };
        if ptr.is_null() {
            // SAFETY: the shim writes a NUL-terminated message into `err` (zeroed beforehand).
            let msg = unsafe { std::ffi::CStr::from_ptr(err.as_ptr()) }.to_string_lossy().into_owned();
            return Err(PlannerError::Coal(msg));
        }
        Ok(Geometry { ptr, api, kind: if convex_hull { "ConvexHull" } else { "BVHModelOBBRSS" } })
    }

    fn shape(kind: c_int, a: f64, b: f64, c: f64, name: &'static str) -> Result<Self> {
        let api = api()?;
        if ![a, b, c].iter().all(|v| v.is_finite() && *v >= 0.0) {
            return Err(PlannerError::Geometry(format!("{name} with a negative or non-finite size")));
        }
        // SAFETY: plain values in, an owned pointer or NULL out.
        let ptr = unsafe { (api.shape)(kind, a, b, c) };
        if ptr.is_null() {
            return Err(PlannerError::Coal(format!("Coal could not make a {name}")));
        }
        Ok(Geometry { ptr, api, kind: name })
    }

    /// A capsule of `radius` around a core segment of `length` along z, centred.
    pub fn capsule(radius: f64, length: f64) -> Result<Self> {
        Self::shape(0, radius, length, 0.0, "Capsule")
    }

    /// A cylinder along z, centred.
    pub fn cylinder(radius: f64, length: f64) -> Result<Self> {
        Self::shape(1, radius, length, 0.0, "Cylinder")
    }

    /// A box of side lengths `size`, centred.
    pub fn cuboid(size: Vec3) -> Result<Self> {
        Self::shape(2, size.x, size.y, size.z, "Box")
    }

    /// A sphere, centred.
    pub fn sphere(radius: f64) -> Result<Self> {
        Self::shape(3, radius, 0.0, 0.0, "Sphere")
    }

    /// True when `self` at `pa` and `other` at `pb` are closer than `margin` (Coal's security
    /// margin; 0: touching or overlapping).
    pub fn collide(&self, pa: &SE3, other: &Geometry, pb: &SE3, margin: f64) -> Result<bool> {
        let (a, b) = (pose(pa), pose(pb));
        // SAFETY: both geometries are alive; the poses are 12 doubles each.
        match unsafe { (self.api.collide)(self.ptr, a.as_ptr(), other.ptr, b.as_ptr(), margin) } {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(PlannerError::Coal(format!("collide({self:?}, {other:?}) failed"))),
        }
    }

    /// Distance between `self` at `pa` and `other` at `pb` (negative when they overlap).
    pub fn distance(&self, pa: &SE3, other: &Geometry, pb: &SE3) -> Result<f64> {
        let (a, b) = (pose(pa), pose(pb));
        // SAFETY: as in `collide`.
        let d = unsafe { (self.api.distance)(self.ptr, a.as_ptr(), other.ptr, b.as_ptr()) };
        if d.is_nan() {
            return Err(PlannerError::Coal(format!("distance({self:?}, {other:?}) failed")));
        }
        Ok(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use memmo_dynamics::spatial::Mat3;

    fn at(x: f64, y: f64, z: f64) -> SE3 {
        SE3::new(Mat3::identity(), Vec3::new(x, y, z))
    }

    /// A unit cube as 12 triangles.
    fn cube() -> (Vec<Vec3>, Vec<[u32; 3]>) {
        let v: Vec<Vec3> = (0..8).map(|i| Vec3::new((i & 1) as f64 - 0.5, ((i >> 1) & 1) as f64 - 0.5, ((i >> 2) & 1) as f64 - 0.5)).collect();
        let t = vec![[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]];
        (v, t)
    }

    #[test]
    fn mesh_and_shape_queries_agree_with_the_geometry() {
        let (v, t) = cube();
        for hull in [false, true] {
            let m = Geometry::mesh(&v, &t, hull).unwrap();
            let s = Geometry::sphere(0.25).unwrap();
            // sphere centre 1.0 from the cube centre along x: 0.25 from the face
            let d = m.distance(&at(0.0, 0.0, 0.0), &s, &at(1.0, 0.0, 0.0)).unwrap();
            assert!((d - 0.25).abs() < 1e-6, "hull {hull}: {d}");
            assert!(!m.collide(&at(0.0, 0.0, 0.0), &s, &at(1.0, 0.0, 0.0), 0.2).unwrap());
            assert!(m.collide(&at(0.0, 0.0, 0.0), &s, &at(1.0, 0.0, 0.0), 0.3).unwrap());
            let c = Geometry::capsule(0.1, 1.0).unwrap();
            assert!(m.collide(&at(0.0, 0.0, 0.0), &c, &at(0.55, 0.0, 0.0), 0.0).unwrap());
        }
    }

    #[test]
    fn bad_meshes_are_errors_not_crashes() {
        let (v, _) = cube();
        assert!(matches!(Geometry::mesh(&v, &[[0, 1, 99]], false), Err(PlannerError::Coal(m)) if m.contains("past the end")));
        assert!(Geometry::mesh(&v[..2], &[], false).is_err());
        assert!(Geometry::sphere(f64::NAN).is_err());
    }
}
