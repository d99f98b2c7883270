//! Centre of mass: position, velocity, acceleration and Jacobian.

use crate::data::{col_motion, Data};
use crate::error::Result;
use crate::jacobian::fill_joint_columns;
use crate::kinematics::{check_data, fk_accelerations, fk_placements, fk_velocities, joint_li};
use crate::model::{check_vector, Model};
use crate::spatial::{cross, m3v, Vec3};

/// Subtree masses and centres of mass (and optionally their velocities / accelerations) from
/// `data.li_mi` (and `data.v`, `data.a`), as Pinocchio's `centerOfMass`. Subtree quantities are
/// expressed in their joint frames, `com[0]` in the world.
#[inline(always)]
fn accumulate<const WITH_V: bool, const WITH_A: bool>(model: &Model, data: &mut Data) -> Vec3 {
    let n = model.njoints();
    data.mass[0] = 0.0;
    data.com[0] = Vec3::zeros();
    data.vcom[0] = Vec3::zeros();
    data.acom[0] = Vec3::zeros();
    for i in 1..n {
        let y = &model.inertias[i];
        data.mass[i] = y.mass;
        data.com[i] = y.lever * y.mass;
        if WITH_V {
            let v = &data.v[i];
            data.vcom[i] = (cross(&v.angular, &y.lever) + v.linear) * y.mass;
        }
        if WITH_A {
            let (v, a) = (&data.v[i], &data.a[i]);
            data.acom[i] = (a.linear + cross(&a.angular, &y.lever) + cross(&v.angular, &(cross(&v.angular, &y.lever) + v.linear))) * y.mass;
        }
    }
    for i in (1..n).rev() {
        let p = model.parents[i];
        let li = &data.li_mi[i];
        let (mi, ci) = (data.mass[i], data.com[i]);
        data.com[p] += m3v(&li.rotation, &ci) + li.translation * mi;
        data.mass[p] += mi;
        if WITH_V {
            let vi = data.vcom[i];
            data.vcom[p] += m3v(&li.rotation, &vi);
        }
        if WITH_A {
            let ai = data.acom[i];
            data.acom[p] += m3v(&li.rotation, &ai);
        }
        if mi > 0.0 {
            let inv = 1.0 / mi;
            data.com[i] *= inv;
            if WITH_V {
                data.vcom[i] *= inv;
            }
            if WITH_A {
                data.acom[i] *= inv;
            }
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
    // Only the relative placements are needed (as in Pinocchio's backward accumulation).
    for i in 1..model.njoints() {
        data.li_mi[i] = joint_li(model, i, q);
    }
    Ok(accumulate::<false, false>(model, data))
}

/// Centre of mass and its velocity (`data.vcom[0]`).
pub fn center_of_mass_v(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) -> Result<(Vec3, Vec3)> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    fk_velocities(model, data, q, v);
    let c = accumulate::<true, false>(model, data);
    Ok((c, data.vcom[0]))
}

/// Centre of mass, its velocity and its acceleration.
pub fn center_of_mass_va(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64]) -> Result<(Vec3, Vec3, Vec3)> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_vector("a", a, model.nv)?;
    fk_accelerations(model, data, q, v, a);
    let c = accumulate::<true, true>(model, data);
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
