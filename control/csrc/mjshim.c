// A thin C layer between memmo's Rust plant and MuJoCo's C API (the headers and library of the
// pinned `mujoco` wheel). It exists for two reasons: the mjSpec / mjModel / mjData structs are
// large and versioned, so Rust sees only this file's small, stable functions; and MuJoCo's
// fatal-error handler must not return, so every call that can raise one runs under setjmp and
// comes back as an error string instead of ending the process.

#include <mujoco/mujoco.h>
#include <setjmp.h>
#include <stdio.h>
#include <string.h>

static _Thread_local jmp_buf* mmj_jump = NULL;
static _Thread_local char mmj_error_text[1024];
static _Thread_local char mmj_warning_text[1024];
static _Thread_local int mmj_warning_count = 0;

static void mmj_on_error(const char* msg) {
  snprintf(mmj_error_text, sizeof mmj_error_text, "%s", msg);
  if (mmj_jump) longjmp(*mmj_jump, 1);
  // no guard (cannot happen through this file's entry points): MuJoCo's default is to exit
  fprintf(stderr, "MuJoCo error outside a guarded call: %s\n", msg);
}

static void mmj_on_warning(const char* msg) {
  snprintf(mmj_warning_text, sizeof mmj_warning_text, "%s", msg);
  mmj_warning_count++;
}

static void mmj_install(void) {
  mju_user_error = mmj_on_error;
  mju_user_warning = mmj_on_warning;
}

#define MMJ_GUARD(err, errsz, fail)                              \
  jmp_buf env__;                                                 \
  jmp_buf* prev__ = mmj_jump;                                    \
  mmj_install();                                                 \
  if (setjmp(env__)) {                                           \
    mmj_jump = prev__;                                           \
    if (err && errsz > 0) snprintf(err, errsz, "%s", mmj_error_text); \
    return fail;                                                 \
  }                                                              \
  mmj_jump = &env__;

#define MMJ_UNGUARD() mmj_jump = prev__;

static void set_err(char* err, int errsz, const char* fmt, const char* a) {
  if (err && errsz > 0) snprintf(err, errsz, fmt, a);
}

int mmj_version(void) { return mj_version(); }

const char* mmj_last_warning(void) { return mmj_warning_text; }
int mmj_warning_total(void) { return mmj_warning_count; }

mjSpec* mmj_parse(const char* xml, char* err, int errsz) {
  MMJ_GUARD(err, errsz, NULL)
  mjSpec* s = mj_parseXMLString(xml, NULL, err, errsz);
  MMJ_UNGUARD()
  return s;
}

void mmj_delete_spec(mjSpec* s) {
  if (s) mj_deleteSpec(s);
}

static mjsJoint* find_joint(mjSpec* s, const char* name) {
  mjsElement* e = mjs_findElement(s, mjOBJ_JOINT, name);
  return e ? mjs_asJoint(e) : NULL;
}

static int guarded_delete(mjSpec* s, mjsElement* e, char* err, int errsz) {
  MMJ_GUARD(err, errsz, -1)
  int rc = mjs_delete(s, e);
  MMJ_UNGUARD()
  return rc;
}

// Welds a hinge joint at `angle`: its body frame is rotated by `angle` about the joint axis
// (the URDF importer puts the joint at the body origin, so the origin does not move) and the
// joint is removed, as Pinocchio's buildReducedModel composes the joint placement with the
// locked joint's motion.
int mmj_lock_hinge(mjSpec* s, const char* name, double angle, char* err, int errsz) {
  mjsJoint* j = find_joint(s, name);
  if (!j) { set_err(err, errsz, "no joint '%s' in the MuJoCo model", name); return -1; }
  if (j->type != mjJNT_HINGE) { set_err(err, errsz, "joint '%s' is not a hinge", name); return -1; }
  if (j->pos[0] != 0 || j->pos[1] != 0 || j->pos[2] != 0) { set_err(err, errsz, "joint '%s' is not at its body's origin", name); return -1; }
  mjsBody* b = mjs_getParent(j->element);
  if (!b) { set_err(err, errsz, "joint '%s' has no body", name); return -1; }
  if (b->alt.type != mjORIENTATION_QUAT) {
    // an orientation given another way (euler, axis-angle): resolve it to the quaternion first
    mjSpec* spec = mjs_getSpec(b->element);
    double q0[4];
    const char* msg = mjs_resolveOrientation(q0, spec->compiler.degree, spec->compiler.eulerseq, &b->alt);
    if (msg && msg[0]) { set_err(err, errsz, "%s", msg); return -1; }
    mju_copy4(b->quat, q0);
    b->alt.type = mjORIENTATION_QUAT;
  }
  double axis[3] = {j->axis[0], j->axis[1], j->axis[2]};
  double n = mju_norm3(axis);
  if (!(n > 0)) { set_err(err, errsz, "joint '%s' has a zero axis", name); return -1; }
  mju_scl3(axis, axis, 1.0 / n);
  double r[4], q[4];
  mju_axisAngle2Quat(r, axis, angle);
  mju_mulQuat(q, b->quat, r);
  mju_normalize4(q);
  mju_copy4(b->quat, q);
  if (guarded_delete(s, j->element, err, errsz) != 0) {
    if (err && errsz > 0 && !err[0]) set_err(err, errsz, "could not remove joint '%s'", name);
    return -1;
  }
  return 0;
}

int mmj_add_free_joint(mjSpec* s, const char* body, char* err, int errsz) {
  mjsBody* b = mjs_findBody(s, body);
  if (!b) { set_err(err, errsz, "no body '%s' in the MuJoCo model", body); return -1; }
  mjsJoint* j = mjs_addFreeJoint(b);
  if (!j) { set_err(err, errsz, "could not add a free joint to '%s'", body); return -1; }
  mjs_setName(j->element, "root_joint");
  return 0;
}

// Armature, damping and friction loss of a joint's dofs (Pinocchio's dynamics has the armature
// and neither of the others, which the URDF importer fills from <dynamics>).
int mmj_set_joint_dof(mjSpec* s, const char* name, double armature, double damping, double frictionloss, char* err, int errsz) {
  mjsJoint* j = find_joint(s, name);
  if (!j) { set_err(err, errsz, "no joint '%s' in the MuJoCo model", name); return -1; }
  j->armature = armature;
  for (int i = 0; i < mjNPOLY + 1; i++) j->damping[i] = 0;
  j->damping[0] = damping;
  j->frictionloss = frictionloss;
  return 0;
}

// Sets the collision filter of every geom (of `body` only when it is not NULL).
int mmj_set_geom_filter(mjSpec* s, const char* body, int contype, int conaffinity, char* err, int errsz) {
  mjsBody* only = NULL;
  if (body) {
    only = mjs_findBody(s, body);
    if (!only) { set_err(err, errsz, "no body '%s' in the MuJoCo model", body); return -1; }
  }
  for (mjsElement* e = mjs_firstElement(s, mjOBJ_GEOM); e; e = mjs_nextElement(s, e)) {
    mjsGeom* g = mjs_asGeom(e);
    if (only && mjs_getParent(e) != only) continue;
    g->contype = contype;
    g->conaffinity = conaffinity;
  }
  return 0;
}

// Adds a geom to a body ("world" for the world body). type: mjtGeom.
int mmj_add_geom(mjSpec* s, const char* body, const char* name, int type, const double size[3], const double pos[3],
                 const double quat[4], int contype, int conaffinity, int condim, const double friction[3], char* err, int errsz) {
  mjsBody* b = strcmp(body, "world") == 0 ? mjs_findBody(s, "world") : mjs_findBody(s, body);
  if (!b) { set_err(err, errsz, "no body '%s' in the MuJoCo model", body); return -1; }
  mjsGeom* g = mjs_addGeom(b, NULL);
  if (!g) { set_err(err, errsz, "could not add geom '%s'", name); return -1; }
  mjs_setName(g->element, name);
  g->type = (mjtGeom)type;
  mju_copy3(g->size, size);
  mju_copy3(g->pos, pos);
  mju_copy4(g->quat, quat);
  g->contype = contype;
  g->conaffinity = conaffinity;
  g->condim = condim;
  mju_copy3(g->friction, friction);
  // contact geoms carry no mass: the body inertias stay the URDF's
  g->density = 0;
  g->mass = 0;
  return 0;
}

// A site at the origin of every body, named after it: sites survive the fusion of static
// bodies, so a link's frame can be read whether or not its body was merged into its parent.
int mmj_add_body_sites(mjSpec* s, char* err, int errsz) {
  for (mjsElement* e = mjs_firstElement(s, mjOBJ_BODY); e; e = mjs_nextElement(s, e)) {
    mjsBody* b = mjs_asBody(e);
    const char* name = mjs_getString(mjs_getName(e));
    if (!name || !name[0] || strcmp(name, "world") == 0) continue;
    mjsSite* site = mjs_addSite(b, NULL);
    if (!site) { set_err(err, errsz, "could not add a site to '%s'", name); return -1; }
    if (mjs_setName(site->element, name) != 0) { set_err(err, errsz, "could not name the site of '%s'", name); return -1; }
  }
  return 0;
}

// A torque motor on a joint: gear 1, control clamped to +-limit.
int mmj_add_motor(mjSpec* s, const char* joint, double limit, char* err, int errsz) {
  if (!find_joint(s, joint)) { set_err(err, errsz, "no joint '%s' in the MuJoCo model", joint); return -1; }
  mjsActuator* a = mjs_addActuator(s, NULL);
  if (!a) { set_err(err, errsz, "could not add a motor to '%s'", joint); return -1; }
  const char* msg = mjs_setToMotor(a);
  if (msg && msg[0]) { set_err(err, errsz, "%s", msg); return -1; }
  a->trntype = mjTRN_JOINT;
  mjs_setString(a->target, joint);
  mjs_setName(a->element, joint);
  for (int i = 0; i < 6; i++) a->gear[i] = 0;
  a->gear[0] = 1;
  a->ctrllimited = mjLIMITED_TRUE;
  a->ctrlrange[0] = -limit;
  a->ctrlrange[1] = limit;
  return 0;
}

void mmj_set_option(mjSpec* s, double timestep, int integrator) {
  s->option.timestep = timestep;
  if (integrator >= 0) s->option.integrator = integrator;
}

mjModel* mmj_compile(mjSpec* s, char* err, int errsz) {
  MMJ_GUARD(err, errsz, NULL)
  mjModel* m = mj_compile(s, NULL);
  MMJ_UNGUARD()
  if (!m) set_err(err, errsz, "%s", mjs_getError(s));
  return m;
}

void mmj_delete_model(mjModel* m) {
  if (m) mj_deleteModel(m);
}

mjData* mmj_make_data(const mjModel* m, char* err, int errsz) {
  MMJ_GUARD(err, errsz, NULL)
  mjData* d = mj_makeData(m);
  MMJ_UNGUARD()
  if (!d) set_err(err, errsz, "%s", "mj_makeData failed");
  return d;
}

void mmj_delete_data(mjData* d) {
  if (d) mj_deleteData(d);
}

// Everything the Rust side reads of a model: sizes and the address tables it maps by name.
typedef struct {
  int nq, nv, nu, nbody, ngeom, njnt;
  double timestep;
  const int* jnt_type;
  const int* jnt_qposadr;
  const int* jnt_dofadr;
  const int* jnt_bodyid;
  const int* geom_bodyid;
  const int* geom_type;
  const int* geom_contype;
  const int* geom_conaffinity;
  const int* body_parentid;
  const int* body_weldid;
  const double* body_mass;
  const double* dof_armature;
  const double* dof_damping;
  const double* dof_frictionloss;
  const double* actuator_ctrlrange;
  const int* actuator_trnid;
  int nsite;
  const int* site_bodyid;
} mmj_model_info;

void mmj_get_model_info(const mjModel* m, mmj_model_info* o) {
  o->nq = m->nq; o->nv = m->nv; o->nu = m->nu; o->nbody = m->nbody; o->ngeom = m->ngeom; o->njnt = m->njnt;
  o->timestep = m->opt.timestep;
  o->jnt_type = m->jnt_type;
  o->jnt_qposadr = m->jnt_qposadr;
  o->jnt_dofadr = m->jnt_dofadr;
  o->jnt_bodyid = m->jnt_bodyid;
  o->geom_bodyid = m->geom_bodyid;
  o->geom_type = m->geom_type;
  o->geom_contype = m->geom_contype;
  o->geom_conaffinity = m->geom_conaffinity;
  o->body_parentid = m->body_parentid;
  o->body_weldid = m->body_weldid;
  o->body_mass = m->body_mass;
  o->dof_armature = m->dof_armature;
  o->dof_damping = m->dof_damping;
  o->dof_frictionloss = m->dof_frictionloss;
  o->actuator_ctrlrange = m->actuator_ctrlrange;
  o->actuator_trnid = m->actuator_trnid;
  o->nsite = m->nsite;
  o->site_bodyid = m->site_bodyid;
}

// The data arrays the Rust side reads and writes (valid for the data's lifetime).
typedef struct {
  double* qpos;
  double* qvel;
  double* qacc;
  double* ctrl;
  double* qfrc_applied;
  double* xfrc_applied;
  const double* qfrc_bias;
  const double* xpos;
  const double* xquat;
  const double* xipos;
  const double* subtree_com;
  const double* actuator_force;
  const double* site_xpos;
  const double* site_xmat;
} mmj_data_ptrs;

void mmj_get_data_ptrs(mjData* d, mmj_data_ptrs* o) {
  o->qpos = d->qpos; o->qvel = d->qvel; o->qacc = d->qacc; o->ctrl = d->ctrl;
  o->qfrc_applied = d->qfrc_applied; o->xfrc_applied = d->xfrc_applied;
  o->qfrc_bias = d->qfrc_bias; o->xpos = d->xpos; o->xquat = d->xquat; o->xipos = d->xipos; o->subtree_com = d->subtree_com;
  o->actuator_force = d->actuator_force;
  o->site_xpos = d->site_xpos;
  o->site_xmat = d->site_xmat;
}

double mmj_time(const mjData* d) { return d->time; }
void mmj_set_time(mjData* d, double t) { d->time = t; }

// Steps `n` times. Returns 0, or -1 with the message in err (a MuJoCo error), or 1 when MuJoCo
// raised a simulation warning (bad qpos/qvel/qacc: it then resets the state itself, so the
// caller must treat the state as diverged).
int mmj_step(const mjModel* m, mjData* d, int n, char* err, int errsz) {
  MMJ_GUARD(err, errsz, -1)
  for (int k = 0; k < n; k++) {
    mj_step(m, d);
    for (int w = mjWARN_BADQPOS; w <= mjWARN_BADQACC; w++) {
      if (d->warning[w].number > 0) {
        MMJ_UNGUARD()
        if (err && errsz > 0) snprintf(err, errsz, "%s", mmj_warning_text[0] ? mmj_warning_text : "MuJoCo reported a non-finite or huge state");
        return 1;
      }
    }
  }
  MMJ_UNGUARD()
  return 0;
}

int mmj_forward(const mjModel* m, mjData* d, char* err, int errsz) {
  MMJ_GUARD(err, errsz, -1)
  mj_forward(m, d);
  MMJ_UNGUARD()
  return 0;
}

void mmj_reset(const mjModel* m, mjData* d) { mj_resetData(m, d); }

void mmj_full_m(const mjModel* m, const mjData* d, double* dst) { mj_fullM(m, d, dst); }

int mmj_name2id(const mjModel* m, int type, const char* name) { return mj_name2id(m, type, name); }

int mmj_ncon(const mjData* d) { return d->ncon; }

void mmj_contact(const mjData* d, int i, int* g1, int* g2, double* dist) {
  const mjContact* c = d->contact + i;
  *g1 = c->geom[0];
  *g2 = c->geom[1];
  *dist = c->dist;
}

// Contact force of contact i in the world frame (normal and friction, force part only).
void mmj_contact_force_world(const mjModel* m, const mjData* d, int i, double out[3]) {
  double f[6];
  mj_contactForce(m, d, i, f);
  const double* fr = d->contact[i].frame;  // rows: normal, tangent 1, tangent 2
  for (int k = 0; k < 3; k++) out[k] = fr[k] * f[0] + fr[3 + k] * f[1] + fr[6 + k] * f[2];
}

void mmj_contact_pos(const mjData* d, int i, double out[3]) { mju_copy3(out, d->contact[i].pos); }

int mmj_save_xml(mjSpec* s, char* xml, int xml_sz, char* err, int errsz) {
  MMJ_GUARD(err, errsz, -1)
  int rc = mj_saveXMLString(s, xml, xml_sz, err, errsz);
  MMJ_UNGUARD()
  return rc;
}
