//! Centre of mass: position, velocity, acceleration and Jacobian.

use crate::data::{col_motion, Data};
use crate::error::Result;
use crate::jacobian::fill_joint_columns;
use crate::kinematics::{check_data, fk_accelerations, fk_placements, fk_velocities};
use crate::model::{check_vector, Model};
use crate::spatial::Vec3;

fn accumulate(model: &Model, data: &mut Data, with_v: bool, with_a: bool) -> Vec3 {
    let n = model.njoints();
    data.mass[0] = 0.0;
    data.com[0] = Vec3::zeros();
    data.vcom[0] = Vec3::zeros();
    data.acom[0] = Vec3::zeros();
    for i in 1..n {
        let y = &model.inertias[i];
        data.mass[i] = y.mass;
        data.com[i] = y.lever * y.mass;
        if with_v {
            let v = &data.v[i];
            data.vcom[i] = (v.angular.cross(&y.lever) + v.linear) * y.mass;
        }
        if with_a {
            let (v, a) = (&data.v[i], &data.a[i]);
            data.acom[i] = (a.linear + a.angular.cross(&y.lever) + v.angular.cross(&(v.angular.cross(&y.lever) + v.linear)))
                * y.mass;
        }
    }
    for i in (1..n).rev() {
        let p = model.parents[i];
        let li = data.li_mi[i];
        let (mi, ci) = (data.mass[i], data.com[i]);
        data.com[p] += li.rotation * ci + li.translation * mi;
        data.mass[p] += mi;
        if with_v {
            let vi = data.vcom[i];
            data.vcom[p] += li.rotation * vi;
        }
        if with_a {
            let ai = data.acom[i];
            data.acom[p] += li.rotation * ai;
        }
        if mi > 0.0 {
            data.com[i] /= mi;
            data.vcom[i] /= mi;
            data.acom[i] /= mi;
        }
    }
    let m0 = data.mass[0];
    if m0 > 0.0 {
        data.com[0] /= m0;
        data.vcom[0] /= m0;
        data.acom[0] /= m0;
    }
    data.com[0]
}

/// Centre of mass of the whole robot in the world frame (also fills subtree quantities).
pub fn center_of_mass(model: &Model, data: &mut Data, q: &[f64]) -> Result<Vec3> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    fk_placements(model, data, q);
    Ok(accumulate(model, data, false, false))
}

/// Centre of mass and its velocity (`data.vcom[0]`).
pub fn center_of_mass_v(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) -> Result<(Vec3, Vec3)> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    fk_velocities(model, data, q, v);
    let c = accumulate(model, data, true, false);
    Ok((c, data.vcom[0]))
}

/// Centre of mass, its velocity and its acceleration.
pub fn center_of_mass_va(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64]) -> Result<(Vec3, Vec3, Vec3)> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_vector("a", a, model.nv)?;
    fk_accelerations(model, data, q, v, a);
    let c = accumulate(model, data, true, true);
    Ok((c, data.vcom[0], data.acom[0]))
}

/// Jacobian of the centre of mass (`data.jcom`, 3 x nv), with the joint Jacobians as a
/// by-product; returns the centre of mass.
pub fn jacobian_center_of_mass(model: &Model, data: &mut Data, q: &[f64]) -> Result<Vec3> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    fk_placements(model, data, q);
    let n = model.njoints();
    data.com[0] = Vec3::zeros();
    data.mass[0] = 0.0;
    for i in 1..n {
        let y = &model.inertias[i];
        data.mass[i] = y.mass;
        data.com[i] = data.o_mi[i].act_point(&y.lever) * y.mass;
    }
    for i in (1..n).rev() {
        fill_joint_columns(model, data, i);
        let j = &model.joints[i];
        let (mi, mci) = (data.mass[i], data.com[i]);
        for k in j.idx_v..j.idx_v + j.nv() {
            let s = col_motion(&data.j, k);
            let col = s.linear * mi + s.angular.cross(&mci);
            data.jcom[(0, k)] = col.x;
            data.jcom[(1, k)] = col.y;
            data.jcom[(2, k)] = col.z;
        }
        let p = model.parents[i];
        data.com[p] += mci;
        data.mass[p] += mi;
    }
    let m0 = data.mass[0];
    if m0 > 0.0 {
        data.jcom /= m0;
        data.com[0] /= m0;
    }
    Ok(data.com[0])
}
