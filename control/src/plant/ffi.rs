//! Declarations of `csrc/mjshim.c` (the only MuJoCo symbols Rust calls).

use std::ffi::{c_char, c_int};

/// `mjSpec` (opaque).
#[repr(C)]
pub struct MjSpec {
    _private: [u8; 0],
}

/// `mjModel` (opaque).
#[repr(C)]
pub struct MjModel {
    _private: [u8; 0],
}

/// `mjData` (opaque).
#[repr(C)]
pub struct MjData {
    _private: [u8; 0],
}

/// `mmj_model_info` of the shim.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct ModelInfo {
    pub nq: c_int,
    pub nv: c_int,
    pub nu: c_int,
    pub nbody: c_int,
    pub ngeom: c_int,
    pub njnt: c_int,
    pub timestep: f64,
    pub jnt_type: *const c_int,
    pub jnt_qposadr: *const c_int,
    pub jnt_dofadr: *const c_int,
    pub jnt_bodyid: *const c_int,
    pub geom_bodyid: *const c_int,
    pub geom_type: *const c_int,
    pub geom_contype: *const c_int,
    pub geom_conaffinity: *const c_int,
    pub body_parentid: *const c_int,
    pub body_weldid: *const c_int,
    pub body_mass: *const f64,
    pub dof_armature: *const f64,
    pub dof_damping: *const f64,
    pub dof_frictionloss: *const f64,
    pub actuator_ctrlrange: *const f64,
    pub actuator_trnid: *const c_int,
    pub nsite: c_int,
    pub site_bodyid: *const c_int,
}

/// `mmj_data_ptrs` of the shim.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct DataPtrs {
    pub qpos: *mut f64,
    pub qvel: *mut f64,
    pub qacc: *mut f64,
    pub ctrl: *mut f64,
    pub qfrc_applied: *mut f64,
    pub xfrc_applied: *mut f64,
    pub qfrc_bias: *const f64,
    pub xpos: *const f64,
    pub xquat: *const f64,
    pub xipos: *const f64,
    pub subtree_com: *const f64,
    pub actuator_force: *const f64,
    pub site_xpos: *const f64,
    pub site_xmat: *const f64,
}

/// `mjtObj` values used here.
pub const OBJ_JOINT: c_int = 3;
pub const OBJ_GEOM: c_int = 5;
pub const OBJ_SITE: c_int = 6;
/// `mjtJoint::mjJNT_FREE`.
pub const JNT_FREE: c_int = 0;
/// `mjtGeom` values used here.
pub const GEOM_PLANE: c_int = 0;
pub const GEOM_CYLINDER: c_int = 5;
pub const GEOM_BOX: c_int = 6;

extern "C" {
    pub fn mmj_version() -> c_int;
    pub fn mmj_parse(xml: *const c_char, err: *mut c_char, errsz: c_int) -> *mut MjSpec;
    pub fn mmj_delete_spec(s: *mut MjSpec);
    pub fn mmj_lock_hinge(s: *mut MjSpec, name: *const c_char, angle: f64, err: *mut c_char, errsz: c_int) -> c_int;
    pub fn mmj_add_free_joint(s: *mut MjSpec, body: *const c_char, err: *mut c_char, errsz: c_int) -> c_int;
    pub fn mmj_set_joint_dof(s: *mut MjSpec, name: *const c_char, armature: f64, damping: f64, frictionloss: f64, err: *mut c_char, errsz: c_int) -> c_int;
    pub fn mmj_set_geom_filter(s: *mut MjSpec, body: *const c_char, contype: c_int, conaffinity: c_int, err: *mut c_char, errsz: c_int) -> c_int;
    #[allow(clippy::too_many_arguments)]
    pub fn mmj_add_geom(
        s: *mut MjSpec,
        body: *const c_char,
        name: *const c_char,
        kind: c_int,
        size: *const f64,
        pos: *const f64,
        quat: *const f64,
        contype: c_int,
        conaffinity: c_int,
        condim: c_int,
        friction: *const f64,
        err: *mut c_char,
        errsz: c_int,
    ) -> c_int;
    pub fn mmj_add_body_sites(s: *mut MjSpec, err: *mut c_char, errsz: c_int) -> c_int;
    pub fn mmj_add_motor(s: *mut MjSpec, joint: *const c_char, limit: f64, err: *mut c_char, errsz: c_int) -> c_int;
    pub fn mmj_set_option(s: *mut MjSpec, timestep: f64, integrator: c_int);
    pub fn mmj_compile(s: *mut MjSpec, err: *mut c_char, errsz: c_int) -> *mut MjModel;
    pub fn mmj_delete_model(m: *mut MjModel);
    pub fn mmj_make_data(m: *const MjModel, err: *mut c_char, errsz: c_int) -> *mut MjData;
    pub fn mmj_delete_data(d: *mut MjData);
    pub fn mmj_get_model_info(m: *const MjModel, out: *mut ModelInfo);
    pub fn mmj_get_data_ptrs(d: *mut MjData, out: *mut DataPtrs);
    pub fn mmj_time(d: *const MjData) -> f64;
    pub fn mmj_step(m: *const MjModel, d: *mut MjData, n: c_int, err: *mut c_char, errsz: c_int) -> c_int;
    pub fn mmj_forward(m: *const MjModel, d: *mut MjData, err: *mut c_char, errsz: c_int) -> c_int;
    pub fn mmj_full_m(m: *const MjModel, d: *const MjData, dst: *mut f64);
    pub fn mmj_name2id(m: *const MjModel, kind: c_int, name: *const c_char) -> c_int;
    pub fn mmj_ncon(d: *const MjData) -> c_int;
    pub fn mmj_contact(d: *const MjData, i: c_int, g1: *mut c_int, g2: *mut c_int, dist: *mut f64);
    pub fn mmj_contact_force_world(m: *const MjModel, d: *const MjData, i: c_int, out: *mut f64);
    pub fn mmj_contact_pos(d: *const MjData, i: c_int, out: *mut f64);
    pub fn mmj_save_xml(s: *mut MjSpec, xml: *mut c_char, xml_sz: c_int, err: *mut c_char, errsz: c_int) -> c_int;
}

/// An error buffer for the shim's `err, errsz` arguments.
pub struct ErrBuf(pub [c_char; 1024]);

impl ErrBuf {
    pub fn new() -> Self {
        Self([0; 1024])
    }
    pub fn ptr(&mut self) -> *mut c_char {
        self.0.as_mut_ptr()
    }
    pub fn len(&self) -> c_int {
        self.0.len() as c_int
    }
    pub fn text(&self) -> String {
        // SAFETY: the buffer is zero-initialised and the shim writes NUL-terminated text into it.
        let s = unsafe { std::ffi::CStr::from_ptr(self.0.as_ptr()) };
        s.to_string_lossy().trim().to_string()
    }
}
