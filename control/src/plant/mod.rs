//! The simulated robot: MuJoCo 4.0.0 compiled at run time from the example-robot-data URDF that
//! the memmo presets are built from.
//!
//! What URDF cannot say is added through MuJoCo's model-editing API (`mjSpec`, in the C shim
//! `csrc/mjshim.c`) before compilation, never through an edited copy of the robot:
//! * the joints a preset locks are welded at their `half_sitting` angle (the child body frame is
//!   rotated about the joint axis and the joint removed, as Pinocchio's `buildReducedModel`
//!   composes the placement), so the plant and the MPC model have the same joints;
//! * a free joint on the root link for the free-flyer presets (`talos-arm6` has a fixed base);
//! * the SRDF rotor armature on every active joint, and no joint damping or friction loss (the
//!   URDF's `<dynamics>`, which MuJoCo imports and Pinocchio ignores);
//! * a torque motor (gear 1, control clamped to the URDF effort limit) per active joint;
//! * the floor, a 20 x 10 cm contact box under each sole, and the pole of the scenario.
//!
//! Collision classes: the floor collides with the sole boxes and with every robot geom except
//! the feet' meshes (so that a knee or a hand on the floor is seen, and counted as a fall); the
//! pole collides with the geoms of one subtree, the left arm by default (the only links that come
//! near it in the scenarios; the other robot geoms would only cost broad-phase time); robot geoms
//! do not collide with each other.
//!
//! Bodies that nothing moves relative to their parent (the links of locked joints, fixed URDF
//! links) are fused into it by MuJoCo's compiler (their inertias added exactly), which makes the
//! kinematics cheaper; every URDF link keeps a site at its origin, so every frame can be read.
//!
//! Coordinates: the plant speaks memmo's (Pinocchio's) state `x = (q, v)`: joint order of the
//! model, free-flyer quaternion `xyzw` and base velocity in the base frame. MuJoCo's free joint
//! has the quaternion `wxyz` and the linear velocity in the world frame; the mapping is
//! `qvel = T v` with `T = diag(R, I_3, P)` (R the base rotation, P the joint permutation), so
//! `M_memmo = T^T M_mujoco T` and `g_memmo = T^T g_mujoco`.

mod ffi;

use crate::error::{ControlError, Result};
use ffi::{DataPtrs, ErrBuf, ModelInfo};
use memmo_dynamics as md;
use memmo_dynamics::presets::{load_model, ModelOptions};
use memmo_dynamics::{JointType, Model, RobotFiles};
use nalgebra::{DMatrix, Matrix3, Quaternion, UnitQuaternion, Vector3};
use std::collections::{BTreeSet, HashMap};
use std::ffi::CString;
use std::path::Path;

/// A vertical pole (the obstacle of the avoid scenario): the scenario crate's, in the world frame.
pub use memmo_scenario::Pole;

/// How the plant is built.
#[derive(Clone, Debug)]
pub struct PlantConfig {
    /// Integration step (0.5 ms: the 2 kHz low level).
    pub timestep: f64,
    /// A floor at z = 0 (default: for free-flyer models only).
    pub floor: Option<bool>,
    /// The pole, if the scenario has one.
    pub pole: Option<Pole>,
    /// Sole frames that get a contact box.
    pub soles: Vec<String>,
    /// Half extents of the sole boxes (0.10, 0.05, 0.005: a 20 x 10 cm sole, 1 cm thick, its
    /// bottom face at the sole frame).
    pub sole_half_extents: [f64; 3],
    /// Sliding, torsional and rolling friction of the floor and soles (1, 0.005, 0.0001).
    pub friction: [f64; 3],
    /// The link whose subtree collides with the pole (`arm_left_1_link`: the left arm); `None`:
    /// every robot geom.
    pub pole_links: Option<String>,
    /// Terrain boxes on the floor (a step, stairs): they collide as the floor does.
    pub terrain: Vec<TerrainBox>,
}

/// A static box of the terrain (world frame, axis-aligned).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TerrainBox {
    /// Centre.
    pub center: [f64; 3],
    /// Half extents.
    pub half_extents: [f64; 3],
}

/// What one sole box feels from the floor and the terrain (world frame, after a step).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SoleContact {
    /// Total contact force on the sole.
    pub force: [f64; 3],
    /// Centre of pressure: the contact points weighted by their normal force (NaN without
    /// contact).
    pub cop: [f64; 3],
    /// Number of contact points.
    pub points: usize,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            timestep: 0.0005,
            floor: None,
            pole: None,
            soles: vec!["left_sole_link".into(), "right_sole_link".into()],
            sole_half_extents: [0.10, 0.05, 0.005],
            friction: [1.0, 0.005, 0.0001],
            pole_links: Some("arm_left_1_link".into()),
            terrain: Vec::new(),
        }
    }
}

/// Contacts seen by the plant at the last step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactSummary {
    /// Contacts between the floor and a robot geom that is not a foot.
    pub body_floor: usize,
    /// Contacts between the pole and a robot geom.
    pub robot_pole: usize,
    /// Contacts between the floor and the sole boxes.
    pub sole_floor: usize,
}

const CLASS_FLOOR: i32 = 1;
const CLASS_POLE: i32 = 2;

/// The MuJoCo plant of a memmo model.
pub struct MujocoPlant {
    spec: *mut ffi::MjSpec,
    model: *mut ffi::MjModel,
    data: *mut ffi::MjData,
    info: ModelInfo,
    ptrs: DataPtrs,
    /// memmo's model of the same robot.
    memmo: Model,
    free_flyer: bool,
    /// MuJoCo qpos / dof address of each memmo joint other than the free flyer, in memmo order.
    joint_qadr: Vec<usize>,
    joint_dofadr: Vec<usize>,
    /// memmo velocity index of each of those joints.
    joint_vidx: Vec<usize>,
    effort: Vec<f64>,
    /// Site of every URDF link, and of every joint (its child link's).
    sites: HashMap<String, i32>,
    sole_geoms: BTreeSet<i32>,
    /// The sole boxes in the order of `config.soles`.
    sole_list: Vec<i32>,
    floor_geom: Option<i32>,
    /// The floor and the terrain boxes.
    ground_geoms: BTreeSet<i32>,
    pole_geom: Option<i32>,
    mfull: Vec<f64>,
    config: PlantConfig,
}

// SAFETY: the plant owns its MuJoCo objects exclusively (no aliasing pointers escape), and
// MuJoCo's model/data may be used from any one thread at a time.
unsafe impl Send for MujocoPlant {}

impl Drop for MujocoPlant {
    fn drop(&mut self) {
        // SAFETY: the pointers were created by the shim and are dropped once.
        unsafe {
            ffi::mmj_delete_data(self.data);
            ffi::mmj_delete_model(self.model);
            ffi::mmj_delete_spec(self.spec);
        }
    }
}

impl std::fmt::Debug for MujocoPlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MujocoPlant").field("model", &self.memmo.name).field("nq", &self.info.nq).field("nv", &self.info.nv).finish()
    }
}

fn cstr(s: &str) -> Result<CString> {
    CString::new(s).map_err(|_| ControlError::InvalidArgument(format!("name with a NUL byte: {s:?}")))
}

fn check(rc: std::ffi::c_int, err: &ErrBuf, what: &str) -> Result<()> {
    if rc == 0 {
        Ok(())
    } else {
        Err(ControlError::Plant(format!("{what}: {}", err.text())))
    }
}

/// The links of a URDF: child link of every joint, parent of every link, and the root link.
struct UrdfTree {
    child_of_joint: HashMap<String, String>,
    parent_of_link: HashMap<String, String>,
    root: String,
}

fn urdf_tree(text: &str) -> Result<UrdfTree> {
    let doc = roxmltree::Document::parse(text).map_err(|e| ControlError::Plant(format!("the URDF does not parse: {e}")))?;
    let robot = doc.root_element();
    let mut child_of_joint = HashMap::new();
    let mut parent_of_link = HashMap::new();
    let mut links = Vec::new();
    for n in robot.children().filter(|n| n.is_element()) {
        match n.tag_name().name() {
            "link" => links.extend(n.attribute("name").map(str::to_string)),
            "joint" if n.attribute("type").is_some() => {
                let name = n.attribute("name").unwrap_or_default().to_string();
                let child = n.children().find(|c| c.has_tag_name("child")).and_then(|c| c.attribute("link"));
                let parent = n.children().find(|c| c.has_tag_name("parent")).and_then(|c| c.attribute("link"));
                if let (Some(c), Some(p)) = (child, parent) {
                    child_of_joint.insert(name, c.to_string());
                    parent_of_link.insert(c.to_string(), p.to_string());
                }
            }
            _ => {}
        }
    }
    let root = links.iter().find(|l| !parent_of_link.contains_key(*l)).cloned().ok_or_else(|| ControlError::Plant("the URDF has no root link".into()))?;
    Ok(UrdfTree { child_of_joint, parent_of_link, root })
}

impl UrdfTree {
    /// `link` and every link below it.
    fn subtree(&self, link: &str) -> BTreeSet<String> {
        let mut out: BTreeSet<String> = [link.to_string()].into();
        loop {
            let more: Vec<String> = self.parent_of_link.iter().filter(|(c, p)| out.contains(*p) && !out.contains(*c)).map(|(c, _)| c.clone()).collect();
            if more.is_empty() {
                return out;
            }
            out.extend(more);
        }
    }
}

/// The URDF text with absolute mesh paths and MuJoCo's compiler settings under which the
/// compiled model equals Pinocchio's on the same file (no inertia balancing or bounding, no
/// fusing of fixed links, collision geometry only).
fn mujoco_urdf(urdf_path: &Path) -> Result<String> {
    let text = std::fs::read_to_string(urdf_path).map_err(|e| ControlError::Io { path: urdf_path.display().to_string(), reason: e.to_string() })?;
    // .../talos_data/robots/talos_reduced.urdf -> .../talos_data
    let data_dir = urdf_path
        .parent()
        .and_then(Path::parent)
        .ok_or_else(|| ControlError::Plant(format!("cannot locate the robot data folder of {}", urdf_path.display())))?;
    let pkg = data_dir.file_name().and_then(|n| n.to_str()).unwrap_or("talos_data");
    let text = text.replace(&format!("package://example-robot-data/robots/{pkg}/"), &format!("{}/", data_dir.display()));
    let compiler = r#"<mujoco><compiler discardvisual="true" fusestatic="true" balanceinertia="false" boundmass="0" boundinertia="0" strippath="false" autolimits="true"/></mujoco>"#;
    let start = text.find("<robot").ok_or_else(|| ControlError::Plant("the URDF has no <robot> element".into()))?;
    let end = text[start..].find('>').map(|i| start + i + 1).ok_or_else(|| ControlError::Plant("unterminated <robot> tag".into()))?;
    Ok(format!("{}{}{}", &text[..end], compiler, &text[end..]))
}

/// A geom added to the scene (frame aligned with its body).
struct Geom {
    kind: std::ffi::c_int,
    size: [f64; 3],
    pos: [f64; 3],
    contype: i32,
    conaffinity: i32,
}

fn add_geom(spec: *mut ffi::MjSpec, body: &str, name: &str, g: &Geom, friction: &[f64; 3]) -> Result<()> {
    let (b, n) = (cstr(body)?, cstr(name)?);
    let identity = [1.0, 0.0, 0.0, 0.0];
    let mut err = ErrBuf::new();
    // SAFETY: valid spec, NUL-terminated names and arrays of the sizes the shim reads.
    let rc = unsafe {
        ffi::mmj_add_geom(
            spec,
            b.as_ptr(),
            n.as_ptr(),
            g.kind,
            g.size.as_ptr(),
            g.pos.as_ptr(),
            identity.as_ptr(),
            g.contype,
            g.conaffinity,
            3,
            friction.as_ptr(),
            err.ptr(),
            err.len(),
        )
    };
    check(rc, &err, name)
}

impl MujocoPlant {
    /// The plant of a memmo preset model built from the installed (or given) Talos files.
    pub fn from_preset(model: &Model, preset: md::Preset, files: Option<&RobotFiles>, config: &PlantConfig) -> Result<Self> {
        let files = match files {
            Some(f) => f.clone(),
            None => RobotFiles::find_talos()?,
        };
        let active = preset.active_joints();
        Self::build(model, &files, active.as_deref(), config)
    }

    /// The plant of `model`, built from `files`; `active` lists the joints the model keeps (every
    /// other URDF joint is welded at the SRDF's `half_sitting`), `None` keeps them all.
    pub fn build(model: &Model, files: &RobotFiles, active: Option<&[String]>, config: &PlantConfig) -> Result<Self> {
        if !(config.timestep > 0.0 && config.timestep.is_finite() && config.timestep <= 0.05) {
            return Err(ControlError::InvalidArgument(format!("the plant time step must be in (0, 0.05] s, got {}", config.timestep)));
        }
        let free_flyer = model.has_free_flyer();
        let full = load_model(&files.urdf, &ModelOptions { free_flyer, srdf: Some(files.srdf.clone()), ..Default::default() })?;
        let q_hs = full.reference_configuration("half_sitting")?.clone();
        let urdf = mujoco_urdf(&files.urdf)?;
        let tree = urdf_tree(&urdf)?;
        let mut err = ErrBuf::new();
        let xml = cstr(&urdf)?;
        // SAFETY: valid NUL-terminated input and error buffer.
        let spec = unsafe { ffi::mmj_parse(xml.as_ptr(), err.ptr(), err.len()) };
        if spec.is_null() {
            return Err(ControlError::Plant(format!("MuJoCo could not parse {}: {}", files.urdf.display(), err.text())));
        }
        let mut plant = Self {
            spec,
            model: std::ptr::null_mut(),
            data: std::ptr::null_mut(),
            // SAFETY: plain-old-data structs, filled after compilation.
            info: unsafe { std::mem::zeroed() },
            ptrs: unsafe { std::mem::zeroed() },
            memmo: model.clone(),
            free_flyer,
            joint_qadr: Vec::new(),
            joint_dofadr: Vec::new(),
            joint_vidx: Vec::new(),
            effort: Vec::new(),
            sites: HashMap::new(),
            sole_geoms: BTreeSet::new(),
            sole_list: Vec::new(),
            floor_geom: None,
            ground_geoms: BTreeSet::new(),
            pole_geom: None,
            mfull: Vec::new(),
            config: config.clone(),
        };
        plant.edit(&full, &q_hs, active, &tree)?;
        plant.compile(&tree)?;
        Ok(plant)
    }

    fn edit(&mut self, full: &Model, q_hs: &nalgebra::DVector<f64>, active: Option<&[String]>, tree: &UrdfTree) -> Result<()> {
        let spec = self.spec;
        let mut err = ErrBuf::new();
        let model = &self.memmo;
        // 1. Weld the locked joints at half_sitting.
        for (i, j) in full.joints.iter().enumerate().skip(1) {
            let name = &full.names[i];
            if matches!(j.kind, JointType::FreeFlyer) || active.is_none_or(|a| a.iter().any(|n| n == name)) {
                continue;
            }
            let angle = match j.kind {
                JointType::Revolute(_) => q_hs[j.idx_q],
                JointType::RevoluteUnbounded(_) => q_hs[j.idx_q + 1].atan2(q_hs[j.idx_q]),
                _ => return Err(ControlError::Plant(format!("joint '{name}' cannot be locked in the plant (only revolute joints)"))),
            };
            let c = cstr(name)?;
            // SAFETY: valid spec, name and buffer.
            check(unsafe { ffi::mmj_lock_hinge(spec, c.as_ptr(), angle, err.ptr(), err.len()) }, &err, "locking a joint")?;
        }
        // 2. The free joint.
        if self.free_flyer {
            let c = cstr(&tree.root)?;
            // SAFETY: as above.
            check(unsafe { ffi::mmj_add_free_joint(spec, c.as_ptr(), err.ptr(), err.len()) }, &err, "adding the free joint")?;
        }
        // 3. Armature, no damping or friction loss, and a motor per active joint (memmo order).
        for (i, j) in model.joints.iter().enumerate().skip(1) {
            if matches!(j.kind, JointType::FreeFlyer) {
                continue;
            }
            if j.nq() != 1 {
                return Err(ControlError::Plant(format!("joint '{}': the plant supports bounded revolute joints only", model.names[i])));
            }
            let c = cstr(&model.names[i])?;
            let (arm, eff) = (model.armature[j.idx_v], model.effort_limit[j.idx_v]);
            if !(eff.is_finite() && eff > 0.0) {
                return Err(ControlError::Plant(format!("joint '{}' has no finite effort limit ({eff})", model.names[i])));
            }
            // SAFETY: as above.
            unsafe {
                check(ffi::mmj_set_joint_dof(spec, c.as_ptr(), arm, 0.0, 0.0, err.ptr(), err.len()), &err, "joint armature")?;
                check(ffi::mmj_add_motor(spec, c.as_ptr(), eff, err.ptr(), err.len()), &err, "motor")?;
            }
        }
        // 4. Collision classes.
        let floor = self.config.floor.unwrap_or(self.free_flyer);
        let pole = self.config.pole.is_some();
        let floor_class = if floor { CLASS_FLOOR } else { 0 };
        // every robot geom: the floor; the pole links: the pole too
        let everything = floor_class | if pole && self.config.pole_links.is_none() { CLASS_POLE } else { 0 };
        // SAFETY: as above (a NULL body means every geom).
        check(unsafe { ffi::mmj_set_geom_filter(spec, std::ptr::null(), 0, everything, err.ptr(), err.len()) }, &err, "collision filter")?;
        let pole_subtree: BTreeSet<String> = match (&self.config.pole_links, pole) {
            (Some(root), true) => {
                if !tree.parent_of_link.contains_key(root) && tree.root != *root {
                    return Err(ControlError::Plant(format!("no link '{root}' in the URDF (pole_links)")));
                }
                tree.subtree(root)
            }
            _ => BTreeSet::new(),
        };
        for link in &pole_subtree {
            let c = cstr(link)?;
            // SAFETY: as above.
            check(unsafe { ffi::mmj_set_geom_filter(spec, c.as_ptr(), 0, floor_class | CLASS_POLE, err.ptr(), err.len()) }, &err, "pole collision filter")?;
        }
        for sole in &self.config.soles {
            if !tree.parent_of_link.contains_key(sole) {
                return Err(ControlError::Plant(format!("no sole link '{sole}' in the URDF")));
            }
            // The foot: the sole's parent link and everything below it (its meshes touch the
            // floor where the box does, so only the box collides with the floor).
            let foot = tree.parent_of_link[sole].clone();
            for link in tree.subtree(&foot) {
                let c = cstr(&link)?;
                let class = if pole_subtree.contains(&link) || (pole && self.config.pole_links.is_none()) { CLASS_POLE } else { 0 };
                // SAFETY: as above.
                check(unsafe { ffi::mmj_set_geom_filter(spec, c.as_ptr(), 0, class, err.ptr(), err.len()) }, &err, "foot collision filter")?;
            }
            if floor {
                let [hx, hy, hz] = self.config.sole_half_extents;
                let geom = Geom { kind: ffi::GEOM_BOX, size: [hx, hy, hz], pos: [0.0, 0.0, hz], contype: 0, conaffinity: CLASS_FLOOR };
                add_geom(spec, sole, &format!("{sole}_box"), &geom, &self.config.friction)?;
            }
        }
        if floor {
            let geom = Geom { kind: ffi::GEOM_PLANE, size: [5.0, 5.0, 0.1], pos: [0.0; 3], contype: CLASS_FLOOR, conaffinity: 0 };
            add_geom(spec, "world", "floor", &geom, &self.config.friction)?;
            for (i, b) in self.config.terrain.iter().enumerate() {
                if !(b.center.iter().chain(&b.half_extents).all(|v| v.is_finite()) && b.half_extents.iter().all(|&h| h > 0.0)) {
                    return Err(ControlError::InvalidArgument(format!("bad terrain box {b:?}")));
                }
                let geom = Geom { kind: ffi::GEOM_BOX, size: b.half_extents, pos: b.center, contype: CLASS_FLOOR, conaffinity: 0 };
                add_geom(spec, "world", &format!("terrain_{i}"), &geom, &self.config.friction)?;
            }
        } else if !self.config.terrain.is_empty() {
            return Err(ControlError::InvalidArgument("terrain boxes need the floor".into()));
        }
        if let Some(p) = self.config.pole {
            if !(p.radius > 0.0) || p.check().is_err() {
                return Err(ControlError::InvalidArgument(format!("bad pole geometry {p:?}")));
            }
            let geom = Geom { kind: ffi::GEOM_CYLINDER, size: [p.radius, 0.5 * p.length, 0.0], pos: [p.x, p.y, p.z], contype: CLASS_POLE, conaffinity: 0 };
            add_geom(spec, "world", "pole", &geom, &self.config.friction)?;
        }
        // SAFETY: valid spec and buffer.
        check(unsafe { ffi::mmj_add_body_sites(spec, err.ptr(), err.len()) }, &err, "link sites")?;
        // SAFETY: valid spec.
        unsafe { ffi::mmj_set_option(spec, self.config.timestep, -1) };
        Ok(())
    }

    fn compile(&mut self, tree: &UrdfTree) -> Result<()> {
        let mut err = ErrBuf::new();
        // SAFETY: valid spec and buffer.
        let m = unsafe { ffi::mmj_compile(self.spec, err.ptr(), err.len()) };
        if m.is_null() {
            return Err(ControlError::Plant(format!("MuJoCo could not compile the model: {}", err.text())));
        }
        self.model = m;
        // SAFETY: valid model.
        let d = unsafe { ffi::mmj_make_data(m, err.ptr(), err.len()) };
        if d.is_null() {
            return Err(ControlError::Plant(format!("MuJoCo data: {}", err.text())));
        }
        self.data = d;
        // SAFETY: valid model and data; the structs are filled by the shim.
        unsafe {
            ffi::mmj_get_model_info(m, &mut self.info);
            ffi::mmj_get_data_ptrs(d, &mut self.ptrs);
        }
        let model = &self.memmo;
        let expected_nv = model.nv;
        if self.info.nv as usize != expected_nv {
            return Err(ControlError::Plant(format!("the plant has {} dofs, the model {expected_nv}", self.info.nv)));
        }
        for (i, j) in model.joints.iter().enumerate().skip(1) {
            if matches!(j.kind, JointType::FreeFlyer) {
                continue;
            }
            let id = self.id(ffi::OBJ_JOINT, &model.names[i])?;
            // SAFETY: id < njnt (name2id succeeded), arrays of njnt entries.
            let (qa, da) = unsafe { (*self.info.jnt_qposadr.add(id as usize), *self.info.jnt_dofadr.add(id as usize)) };
            self.joint_qadr.push(qa as usize);
            self.joint_dofadr.push(da as usize);
            self.joint_vidx.push(j.idx_v);
            self.effort.push(model.effort_limit[j.idx_v]);
        }
        if self.free_flyer {
            let id = self.id(ffi::OBJ_JOINT, "root_joint")?;
            // SAFETY: as above.
            let (qa, da, ty) =
                unsafe { (*self.info.jnt_qposadr.add(id as usize), *self.info.jnt_dofadr.add(id as usize), *self.info.jnt_type.add(id as usize)) };
            if qa != 0 || da != 0 || ty != ffi::JNT_FREE {
                return Err(ControlError::Plant("the free joint is not the plant's first joint".into()));
            }
        }
        // sites of the URDF links (and of joint frames: a joint's frame is its child link's)
        for link in tree.parent_of_link.keys().chain(std::iter::once(&tree.root)) {
            if let Ok(id) = self.id(ffi::OBJ_SITE, link) {
                self.sites.insert(link.clone(), id);
            }
        }
        for (j, c) in &tree.child_of_joint {
            if let Some(&id) = self.sites.get(c) {
                self.sites.entry(j.clone()).or_insert(id);
            }
        }
        // the free flyer's frame is the root link's
        if let Some(&site) = self.sites.get(&tree.root) {
            self.sites.insert("root_joint".into(), site);
        }
        self.floor_geom = self.id(ffi::OBJ_GEOM, "floor").ok();
        self.ground_geoms = self.floor_geom.into_iter().collect();
        for i in 0..self.config.terrain.len() {
            self.ground_geoms.insert(self.id(ffi::OBJ_GEOM, &format!("terrain_{i}"))?);
        }
        self.pole_geom = self.id(ffi::OBJ_GEOM, "pole").ok();
        self.sole_list.clear();
        for sole in &self.config.soles {
            if let Ok(g) = self.id(ffi::OBJ_GEOM, &format!("{sole}_box")) {
                self.sole_geoms.insert(g);
                self.sole_list.push(g);
            }
        }
        self.mfull = vec![0.0; expected_nv * expected_nv];
        Ok(())
    }

    fn id(&self, kind: std::ffi::c_int, name: &str) -> Result<i32> {
        let c = cstr(name)?;
        // SAFETY: valid model and name.
        let id = unsafe { ffi::mmj_name2id(self.model, kind, c.as_ptr()) };
        if id < 0 {
            Err(ControlError::Plant(format!("no object '{name}' in the MuJoCo model")))
        } else {
            Ok(id)
        }
    }

    /// memmo's model of the plant's robot.
    pub fn memmo_model(&self) -> &Model {
        &self.memmo
    }

    /// Integration step.
    pub fn timestep(&self) -> f64 {
        self.info.timestep
    }

    /// Simulated time.
    pub fn time(&self) -> f64 {
        // SAFETY: valid data.
        unsafe { ffi::mmj_time(self.data) }
    }

    /// Number of actuated joints (motors), in memmo's joint order.
    pub fn nu(&self) -> usize {
        self.effort.len()
    }

    /// Effort limits of the motors.
    pub fn effort_limits(&self) -> &[f64] {
        &self.effort
    }

    /// `(nq, nv)` of MuJoCo's model (nq is memmo's for a fixed base; memmo's nq for a free flyer
    /// too, since both quaternions have 4 entries).
    pub fn dims(&self) -> (usize, usize) {
        (self.info.nq as usize, self.info.nv as usize)
    }

    fn slice(&self, p: *const f64, n: usize) -> &[f64] {
        // SAFETY: `p` is one of the data's arrays with at least `n` entries.
        unsafe { std::slice::from_raw_parts(p, n) }
    }

    fn base_rotation(&self) -> Matrix3<f64> {
        let q = self.slice(self.ptrs.qpos, 7);
        UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[4], q[5], q[6])).to_rotation_matrix().into_inner()
    }

    /// Writes memmo's state `x = (q, v)` into the plant (and updates its kinematics).
    pub fn set_state(&mut self, x: &[f64]) -> Result<()> {
        let (nq, nv) = (self.memmo.nq, self.memmo.nv);
        if x.len() != nq + nv {
            return Err(ControlError::InvalidArgument(format!("state has {} entries, expected {}", x.len(), nq + nv)));
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(ControlError::InvalidArgument(format!("state[{i}] is not finite")));
        }
        let (q, v) = x.split_at(nq);
        // SAFETY: qpos / qvel have info.nq / info.nv entries (nq and nv of memmo, checked at build).
        let (qpos, qvel) = unsafe {
            (std::slice::from_raw_parts_mut(self.ptrs.qpos, self.info.nq as usize), std::slice::from_raw_parts_mut(self.ptrs.qvel, self.info.nv as usize))
        };
        let mut off_q = 0;
        let mut off_v = 0;
        if self.free_flyer {
            let quat = Quaternion::new(q[6], q[3], q[4], q[5]);
            if (quat.norm() - 1.0).abs() > 1e-6 {
                return Err(ControlError::InvalidArgument("state: the base quaternion is not normalized".into()));
            }
            qpos[..3].copy_from_slice(&q[..3]);
            qpos[3..7].copy_from_slice(&[q[6], q[3], q[4], q[5]]);
            let r = UnitQuaternion::from_quaternion(quat).to_rotation_matrix().into_inner();
            let lin = r * Vector3::new(v[0], v[1], v[2]);
            qvel[..3].copy_from_slice(lin.as_slice());
            qvel[3..6].copy_from_slice(&v[3..6]);
            off_q = 7;
            off_v = 6;
        }
        for (k, (&qa, &da)) in self.joint_qadr.iter().zip(&self.joint_dofadr).enumerate() {
            qpos[qa] = q[off_q + k];
            qvel[da] = v[off_v + k];
        }
        self.forward()
    }

    /// Reads the plant's state as memmo's `x = (q, v)`.
    pub fn state_into(&self, x: &mut [f64]) {
        let (nq, nv) = (self.memmo.nq, self.memmo.nv);
        debug_assert_eq!(x.len(), nq + nv);
        let qpos = self.slice(self.ptrs.qpos, self.info.nq as usize);
        let qvel = self.slice(self.ptrs.qvel, self.info.nv as usize);
        let (q, v) = x.split_at_mut(nq);
        let mut off_q = 0;
        let mut off_v = 0;
        if self.free_flyer {
            q[..3].copy_from_slice(&qpos[..3]);
            q[3..7].copy_from_slice(&[qpos[4], qpos[5], qpos[6], qpos[3]]);
            let lin = self.base_rotation().transpose() * Vector3::new(qvel[0], qvel[1], qvel[2]);
            v[..3].copy_from_slice(lin.as_slice());
            v[3..6].copy_from_slice(&qvel[3..6]);
            off_q = 7;
            off_v = 6;
        }
        for (k, (&qa, &da)) in self.joint_qadr.iter().zip(&self.joint_dofadr).enumerate() {
            q[off_q + k] = qpos[qa];
            v[off_v + k] = qvel[da];
        }
    }

    /// The plant's state as a new vector.
    pub fn state(&self) -> Vec<f64> {
        let mut x = vec![0.0; self.memmo.nq + self.memmo.nv];
        self.state_into(&mut x);
        x
    }

    /// Recomputes the kinematics and dynamics quantities of the current state (no integration).
    pub fn forward(&mut self) -> Result<()> {
        let mut err = ErrBuf::new();
        // SAFETY: valid model and data.
        check(unsafe { ffi::mmj_forward(self.model, self.data, err.ptr(), err.len()) }, &err, "mj_forward")
    }

    /// Applies `tau` (one torque per motor, memmo order; clamped by MuJoCo to the effort limits)
    /// for `n` steps. A state MuJoCo rejects (non-finite or huge; it would reset the robot) or a
    /// non-finite state afterwards is [`ControlError::Diverged`].
    pub fn step(&mut self, tau: &[f64], n: usize) -> Result<()> {
        if tau.len() != self.nu() {
            return Err(ControlError::InvalidArgument(format!("tau has {} entries, the plant {} motors", tau.len(), self.nu())));
        }
        // SAFETY: ctrl has nu entries.
        let ctrl = unsafe { std::slice::from_raw_parts_mut(self.ptrs.ctrl, self.info.nu as usize) };
        ctrl.copy_from_slice(tau);
        let mut err = ErrBuf::new();
        let t = self.time();
        // SAFETY: valid model and data.
        let rc = unsafe { ffi::mmj_step(self.model, self.data, n as std::ffi::c_int, err.ptr(), err.len()) };
        match rc {
            0 => {}
            1 => return Err(ControlError::Diverged { t, why: format!("MuJoCo: {}", err.text()) }),
            _ => return Err(ControlError::Plant(format!("mj_step: {}", err.text()))),
        }
        let qpos = self.slice(self.ptrs.qpos, self.info.nq as usize);
        let qvel = self.slice(self.ptrs.qvel, self.info.nv as usize);
        if qpos.iter().chain(qvel).any(|v| !v.is_finite()) {
            return Err(ControlError::Diverged { t: self.time(), why: "non-finite plant state".into() });
        }
        Ok(())
    }

    /// Sets the external force and torque (world frame, applied at the body's centre of mass) on
    /// a body (a URDF link or joint frame name); zero clears it.
    pub fn set_external_wrench(&mut self, body: &str, force: [f64; 3], torque: [f64; 3]) -> Result<()> {
        let b = self.body_id(body)?;
        self.set_external_wrench_id(b, force, torque);
        Ok(())
    }

    /// [`Self::set_external_wrench`] by frame id ([`Self::body_id`]): on the body the frame's
    /// link is part of.
    pub fn set_external_wrench_id(&mut self, frame: i32, force: [f64; 3], torque: [f64; 3]) {
        if frame < 0 || frame >= self.info.nsite {
            return;
        }
        // SAFETY: 0 <= frame < nsite.
        let body = unsafe { *self.info.site_bodyid.add(frame as usize) };
        if body <= 0 || body >= self.info.nbody {
            // welded to the world: nothing to push
            return;
        }
        // SAFETY: xfrc_applied has nbody x 6 entries and 0 <= body < nbody.
        let x = unsafe { std::slice::from_raw_parts_mut(self.ptrs.xfrc_applied, 6 * self.info.nbody as usize) };
        let b = body as usize;
        x[6 * b..6 * b + 3].copy_from_slice(&force);
        x[6 * b + 3..6 * b + 6].copy_from_slice(&torque);
    }

    /// The frame id of the root link (the base of a free-flyer model).
    pub fn base_body(&self) -> i32 {
        self.body_id("root_joint").unwrap_or(-1)
    }

    /// The plant's handle of a frame: a URDF link, a joint (its child link's frame; `root_joint`
    /// is the root link's).
    pub fn body_id(&self, name: &str) -> Result<i32> {
        if let Some(&s) = self.sites.get(name) {
            return Ok(s);
        }
        Err(ControlError::InvalidArgument(format!("no body or frame '{name}' in the plant")))
    }

    /// World position of a frame (as of the last step or forward).
    pub fn body_position(&self, frame: i32) -> [f64; 3] {
        let x = self.slice(self.ptrs.site_xpos, 3 * self.info.nsite as usize);
        let b = frame as usize;
        [x[3 * b], x[3 * b + 1], x[3 * b + 2]]
    }

    /// World rotation of a frame, row-major (as of the last step or forward).
    pub fn body_rotation(&self, frame: i32) -> [f64; 9] {
        let x = self.slice(self.ptrs.site_xmat, 9 * self.info.nsite as usize);
        let b = 9 * frame as usize;
        let mut r = [0.0; 9];
        r.copy_from_slice(&x[b..b + 9]);
        r
    }

    /// Bodies that move (not welded to the world: for a fixed base, the locked legs and the
    /// base are part of the world, as in Pinocchio's reduced model).
    fn moving_bodies(&self) -> impl Iterator<Item = usize> + '_ {
        let weld = self.slice_i32(self.info.body_weldid, self.info.nbody as usize);
        (1..self.info.nbody as usize).filter(move |&b| weld[b] != 0)
    }

    fn slice_i32(&self, p: *const i32, n: usize) -> &[i32] {
        // SAFETY: `p` is one of the model's arrays with at least `n` entries.
        unsafe { std::slice::from_raw_parts(p, n) }
    }

    /// Total mass of the moving bodies (Pinocchio's total mass of the same model).
    pub fn total_mass(&self) -> f64 {
        let m = self.slice(self.info.body_mass, self.info.nbody as usize);
        self.moving_bodies().map(|b| m[b]).sum()
    }

    /// Centre of mass of the moving bodies (as of the last step or forward).
    pub fn center_of_mass(&self) -> [f64; 3] {
        let m = self.slice(self.info.body_mass, self.info.nbody as usize);
        let x = self.slice(self.ptrs.xipos, 3 * self.info.nbody as usize);
        let mut c = [0.0; 3];
        let mut total = 0.0;
        for b in self.moving_bodies() {
            total += m[b];
            for k in 0..3 {
                c[k] += m[b] * x[3 * b + k];
            }
        }
        c.map(|v| v / total)
    }

    /// `T` with `qvel = T v` at the current base orientation (see the module doc).
    fn velocity_map(&self) -> DMatrix<f64> {
        let nv = self.memmo.nv;
        let mut t = DMatrix::zeros(nv, nv);
        let mut off = 0;
        if self.free_flyer {
            let r = self.base_rotation();
            for i in 0..3 {
                for j in 0..3 {
                    t[(i, j)] = r[(i, j)];
                }
                t[(3 + i, 3 + i)] = 1.0;
            }
            off = 6;
        }
        for (k, &da) in self.joint_dofadr.iter().enumerate() {
            t[(da, off + k)] = 1.0;
        }
        t
    }

    /// The joint-space inertia matrix (with armature) at the current state, in memmo's velocity
    /// coordinates.
    pub fn mass_matrix(&mut self) -> DMatrix<f64> {
        let nv = self.memmo.nv;
        // SAFETY: mfull has nv x nv entries; the shim writes the dense row-major matrix.
        unsafe { ffi::mmj_full_m(self.model, self.data, self.mfull.as_mut_ptr()) };
        let m = DMatrix::from_row_slice(nv, nv, &self.mfull);
        let t = self.velocity_map();
        t.transpose() * m * t
    }

    /// The bias forces `C(q, v) + g(q)` at the current state, in memmo's coordinates (at zero
    /// velocity: the generalised gravity).
    pub fn bias_forces(&self) -> nalgebra::DVector<f64> {
        let nv = self.memmo.nv;
        let b = nalgebra::DVector::from_column_slice(self.slice(self.ptrs.qfrc_bias, nv));
        self.velocity_map().transpose() * b
    }

    /// Contacts of the last step by class.
    pub fn contacts(&self) -> ContactSummary {
        let mut s = ContactSummary::default();
        // SAFETY: valid data.
        let n = unsafe { ffi::mmj_ncon(self.data) };
        for i in 0..n {
            let (mut g1, mut g2, mut dist) = (0, 0, 0.0);
            // SAFETY: i < ncon.
            unsafe { ffi::mmj_contact(self.data, i, &mut g1, &mut g2, &mut dist) };
            let other = |g: i32| if g == g1 { g2 } else { g1 };
            let ground = if self.ground_geoms.contains(&g1) { Some(g1) } else { Some(g2).filter(|g| self.ground_geoms.contains(g)) };
            if let Some(f) = ground {
                let o = other(f);
                // the feet's own meshes do not collide with the floor: any other geom is a body
                if self.sole_geoms.contains(&o) {
                    s.sole_floor += 1;
                } else {
                    s.body_floor += 1;
                }
            } else if self.pole_geom.is_some_and(|p| p == g1 || p == g2) {
                s.robot_pole += 1;
            }
        }
        s
    }

    /// The contact force and centre of pressure of each sole box (in the order of the
    /// configuration's `soles`) from the floor and the terrain, as of the last step.
    pub fn sole_contacts(&self, out: &mut [SoleContact]) {
        for o in out.iter_mut() {
            *o = SoleContact::default();
        }
        // at most a few soles: no allocation on the plant's hot path
        let mut wsum = [0.0f64; 8];
        // SAFETY: valid data.
        let n = unsafe { ffi::mmj_ncon(self.data) };
        for i in 0..n {
            let (mut g1, mut g2, mut dist) = (0, 0, 0.0);
            // SAFETY: i < ncon.
            unsafe { ffi::mmj_contact(self.data, i, &mut g1, &mut g2, &mut dist) };
            let (sole, sign) = if self.ground_geoms.contains(&g1) {
                (g2, 1.0)
            } else if self.ground_geoms.contains(&g2) {
                (g1, -1.0)
            } else {
                continue;
            };
            let Some(j) = self.sole_list.iter().position(|&g| g == sole) else { continue };
            if j >= out.len().min(wsum.len()) {
                continue;
            }
            let (mut f, mut p) = ([0.0; 3], [0.0; 3]);
            // SAFETY: i < ncon, 3-arrays. The normal points from geom 1 to geom 2: the force on
            // geom 2 is +f.
            unsafe {
                ffi::mmj_contact_force_world(self.model, self.data, i, f.as_mut_ptr());
                ffi::mmj_contact_pos(self.data, i, p.as_mut_ptr());
            }
            let o = &mut out[j];
            o.force.iter_mut().zip(&f).for_each(|(a, b)| *a += sign * b);
            let w = (sign * f[2]).max(0.0);
            o.cop.iter_mut().zip(&p).for_each(|(a, b)| *a += w * b);
            wsum[j] += w;
            o.points += 1;
        }
        for (o, &w) in out.iter_mut().zip(wsum.iter()) {
            if w > 0.0 {
                o.cop = o.cop.map(|c| c / w);
            } else {
                o.cop = [f64::NAN; 3];
            }
        }
    }

    /// The compiled model as MJCF (for a viewer or for MuJoCo's own tools).
    pub fn to_xml(&self) -> Result<String> {
        let mut buf = vec![0 as std::ffi::c_char; 1 << 22];
        let mut err = ErrBuf::new();
        // SAFETY: valid spec and buffers.
        let rc = unsafe { ffi::mmj_save_xml(self.spec, buf.as_mut_ptr(), buf.len() as std::ffi::c_int, err.ptr(), err.len()) };
        if rc != 0 {
            return Err(ControlError::Plant(format!("saving the MJCF: {}", err.text())));
        }
        // SAFETY: NUL-terminated by MuJoCo.
        Ok(unsafe { std::ffi::CStr::from_ptr(buf.as_ptr()) }.to_string_lossy().into_owned())
    }

    /// MuJoCo's version number (400 for 4.0.0).
    pub fn mujoco_version() -> i32 {
        // SAFETY: no arguments.
        unsafe { ffi::mmj_version() }
    }
}
