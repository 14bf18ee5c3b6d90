//! Geometry: conventions, analytic warps, property tests, finite-difference gradients.

use burn::tensor::Tensor;
use cbwloss::geometry::{
    backproject, bilinear_sample, camera_flow_warp, invert_pose, pose_vec_to_mat, project,
    Intrinsics, Se3,
};
use proptest::prelude::*;

use crate::common::*;

fn k_batch(k: Intrinsics, b: usize) -> (Tensor<B, 3>, Tensor<B, 3>) {
    Intrinsics::batch_tensors::<B>(&vec![k; b], &dev())
}

fn identity_pose(b: usize) -> Tensor<B, 3> {
    pose_vec_to_mat(tensor(vec![0.0; 6 * b], [b, 6]))
}

#[test]
fn identity_pose_gives_identity_warp() {
    let (h, w) = (6, 9);
    let k = Intrinsics::new(7.0, 6.5, 4.2, 2.7);
    let (kt, ki) = k_batch(k, 2);
    let depth: Vec<f32> = pseudo_random(2 * h * w, 1)
        .iter()
        .map(|v| (1.0 + 9.0 * v) as f32)
        .collect();
    let depth = tensor(depth, [2, 1, h, w]);
    let warp = camera_flow_warp(depth.clone(), kt, ki, identity_pose(2));
    assert!(
        max_abs_diff(&to_vec(warp.flow.clone()), &vec![0.0; 2 * 2 * h * w]) < tol::GEOMETRY_F32
    );
    assert!(max_abs_diff(&to_vec(warp.computed_depth), &to_vec(depth)) < tol::GEOMETRY_F32);
    assert_eq!(
        to_vec(warp.valid),
        vec![1.0; 2 * h * w],
        "every pixel maps onto itself, in view"
    );
    let img = tensor(
        pseudo_random(2 * 3 * h * w, 2)
            .iter()
            .map(|v| *v as f32)
            .collect(),
        [2, 3, h, w],
    );
    let warped = bilinear_sample(img.clone(), warp.pixels);
    assert!(max_abs_diff(&to_vec(warped), &to_vec(img)) < tol::GEOMETRY_F32);
}

#[test]
fn pure_translation_shifts_by_fx_tx_over_z() {
    let (h, w) = (8, 12);
    let k = Intrinsics::new(10.0, 11.0, 5.5, 3.5);
    let (kt, ki) = k_batch(k, 1);
    let (z, tx, ty) = (4.0f32, 0.8f32, -0.4f32);
    let pose = pose_vec_to_mat(tensor(vec![tx, ty, 0.0, 0.0, 0.0, 0.0], [1, 6]));
    let warp = camera_flow_warp(tensor(vec![z; h * w], [1, 1, h, w]), kt, ki, pose);
    let flow = to_vec(warp.flow);
    let (fx_expected, fy_expected) = (10.0 * tx as f64 / z as f64, 11.0 * ty as f64 / z as f64);
    for i in 0..h * w {
        assert!(
            (flow[i] - fx_expected).abs() < tol::GEOMETRY_F32,
            "x flow {} vs {}",
            flow[i],
            fx_expected
        );
        assert!((flow[h * w + i] - fy_expected).abs() < tol::GEOMETRY_F32);
    }
    // Pixels pushed past the right border are invalid; the rest valid.
    let valid = to_vec(warp.valid);
    for y in 0..h {
        for x in 0..w {
            let tolerance = cbwloss::geometry::sample::BORDER_TOLERANCE;
            let inside = (x as f64 + fx_expected) <= (w - 1) as f64 + tolerance
                && (y as f64 + fy_expected) >= -tolerance;
            assert_eq!(valid[y * w + x] == 1.0, inside, "validity at ({x}, {y})");
        }
    }
}

#[test]
fn points_behind_the_camera_are_invalid_and_finite() {
    let k = Intrinsics::new(5.0, 5.0, 2.0, 2.0);
    let (kt, ki) = k_batch(k, 1);
    // Move the camera 10 m forward: points at 2 m end up behind it.
    let pose = pose_vec_to_mat(tensor(vec![0.0, 0.0, -10.0, 0.0, 0.0, 0.0], [1, 6]));
    let warp = camera_flow_warp(tensor(vec![2.0; 25], [1, 1, 5, 5]), kt, ki, pose);
    assert!(to_vec(warp.valid).iter().all(|v| *v == 0.0));
    assert!(to_vec(warp.pixels).iter().all(|v| v.is_finite()));
}

#[test]
fn euler_order_is_rx_ry_rz() {
    let (a, b, c) = (0.3f64, -0.2f64, 0.7f64);
    let r = Se3::from_vec([0.0, 0.0, 0.0, a, b, c]).r;
    // Rx·Ry·Rz written out by hand: first row is [cb·cc, -cb·sc, sb].
    let expected_row0 = [b.cos() * c.cos(), -b.cos() * c.sin(), b.sin()];
    let expected_row2 = [
        -a.cos() * b.sin() * c.cos() + a.sin() * c.sin(),
        a.cos() * b.sin() * c.sin() + a.sin() * c.cos(),
        a.cos() * b.cos(),
    ];
    for j in 0..3 {
        assert!((r[0][j] - expected_row0[j]).abs() < 1e-12);
        assert!((r[2][j] - expected_row2[j]).abs() < 1e-12);
    }
    // The tensor version agrees with the f64 one.
    let m = to_vec(pose_vec_to_mat(tensor(
        vec![1.0, 2.0, 3.0, a as f32, b as f32, c as f32],
        [1, 6],
    )));
    let s = Se3::from_vec([1.0, 2.0, 3.0, a, b, c]).to_row_major_3x4();
    assert!(max_abs_diff(&m, &s) < tol::POSE_F32);
}

#[test]
fn intrinsics_follow_resize_crop_and_flip() {
    // KITTI 2011_09_26 P_rect_02 at 1242x375, resized to 832x256 (the field's numbers).
    let k = Intrinsics::new(721.5377, 721.5377, 609.5593, 172.854).resized((375, 1242), (256, 832));
    assert!((k.fx - 483.35).abs() < 0.01 && (k.cx - 408.34).abs() < 0.01);
    assert!((k.fy - 492.57).abs() < 0.01 && (k.cy - 118.00).abs() < 0.01);
    let c = k.cropped(10.0, 4.0);
    assert_eq!((c.cx, c.cy), (k.cx - 10.0, k.cy - 4.0));
    // Flip: a 3-D point projects to x in the original and to W-1-x in the flipped image when
    // its X is mirrored.
    let base = Intrinsics::new(100.0, 100.0, 40.0, 30.0);
    let f = base.flipped(128);
    let (px, pz) = (1.3, 5.0);
    let x = base.fx * px / pz + base.cx;
    let x_flipped = f.fx * (-px) / pz + f.cx;
    assert!((x_flipped - (127.0 - x)).abs() < 1e-9);
}

#[test]
fn sampling_at_pixel_centres_is_exact_and_outside_is_zero() {
    let img = tensor((0..12).map(|v| v as f32).collect(), [1, 1, 3, 4]);
    let pix = tensor(vec![0.0, 0.0, 3.0, 2.0, 1.5, 1.0, -2.0, 1.0], [1, 1, 4, 2]);
    let out = to_vec(bilinear_sample(img, pix));
    assert!(max_abs_diff(&out, &[0.0, 11.0, 5.5, 0.0]) < 1e-6, "{out:?}");
}

/// f(image, grid) = Σ weight·sample(image, grid); compares autodiff with central differences.
#[test]
fn sampling_gradients_match_finite_differences_in_f64() {
    let (h, w, ho, wo) = (5, 7, 3, 4);
    let img_v = pseudo_random(2 * h * w, 3);
    // Coordinates away from integers (bilinear is not differentiable there), some near borders.
    let pix_v: Vec<f64> = pseudo_random(ho * wo * 2, 4)
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let span = if i % 2 == 0 {
                (w - 1) as f64
            } else {
                (h - 1) as f64
            };
            let x = v * span;
            if (x - x.round()).abs() < 0.05 {
                x + 0.1
            } else {
                x
            }
        })
        .collect();
    let weight = pseudo_random(2 * ho * wo, 5);
    let f = |img: &[f64], pix: &[f64]| -> f64 {
        let out = bilinear_sample(
            tensor_f64(img.to_vec(), [1, 2, h, w]),
            tensor_f64(pix.to_vec(), [1, ho, wo, 2]),
        );
        to_vec(out).iter().zip(&weight).map(|(a, b)| a * b).sum()
    };
    let img_t = tensor_f64(img_v.clone(), [1, 2, h, w]).require_grad();
    let pix_t = tensor_f64(pix_v.clone(), [1, ho, wo, 2]).require_grad();
    let out = bilinear_sample(img_t.clone(), pix_t.clone());
    let loss = (out * tensor_f64(weight.clone(), [1, 2, ho, wo])).sum();
    let grads = loss.backward();
    let g_img = to_vec(img_t.grad(&grads).expect("image gradient"));
    let g_pix = to_vec(pix_t.grad(&grads).expect("grid gradient"));
    let eps = 1e-6;
    for i in 0..img_v.len() {
        let (mut p, mut m) = (img_v.clone(), img_v.clone());
        p[i] += eps;
        m[i] -= eps;
        let fd = (f(&p, &pix_v) - f(&m, &pix_v)) / (2.0 * eps);
        assert!(
            (fd - g_img[i]).abs() < tol::GRADIENT_F64,
            "d/dimage[{i}]: fd {fd} vs {}",
            g_img[i]
        );
    }
    for i in 0..pix_v.len() {
        let (mut p, mut m) = (pix_v.clone(), pix_v.clone());
        p[i] += eps;
        m[i] -= eps;
        let fd = (f(&img_v, &p) - f(&img_v, &m)) / (2.0 * eps);
        assert!(
            (fd - g_pix[i]).abs() < tol::GRADIENT_F64,
            "d/dpixel[{i}]: fd {fd} vs {}",
            g_pix[i]
        );
    }
}

fn pose_strategy() -> impl Strategy<Value = [f32; 6]> {
    (
        prop::array::uniform3(-5.0f32..5.0),
        prop::array::uniform3(-1.5f32..1.5),
    )
        .prop_map(|(t, r)| [t[0], t[1], t[2], r[0], r[1], r[2]])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn pose_times_its_inverse_is_identity(v in pose_strategy()) {
        let t = pose_vec_to_mat(tensor(v.to_vec(), [1, 6]));
        let inv = invert_pose(t.clone());
        // Compose as 4x4: [R|t]·[R'|t'] = [R·R' | R·t' + t].
        let r = t.clone().narrow(2, 0, 3);
        let tr = t.narrow(2, 3, 1);
        let ri = inv.clone().narrow(2, 0, 3);
        let ti = inv.narrow(2, 3, 1);
        let rr = to_vec(r.clone().matmul(ri));
        let tt = to_vec(r.matmul(ti) + tr);
        let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        prop_assert!(max_abs_diff(&rr, &eye) < tol::POSE_F32 * 10.0);
        prop_assert!(max_abs_diff(&tt, &[0.0; 3]) < tol::POSE_F32 * 10.0);
        // And the f64 form agrees with the closed form.
        let s = Se3::from_vec(v.map(|x| x as f64));
        let id = s.compose(&s.inverse());
        prop_assert!(id.translation_norm() < 1e-12 && id.rotation_angle() < 1e-7);
        let back = Se3::from_vec(s.to_vec());
        prop_assert!(max_abs_diff(&back.to_row_major_3x4(), &s.to_row_major_3x4()) < 1e-9);
    }

    #[test]
    fn project_of_backproject_is_the_pixel_grid(
        fx in 2.0f64..50.0, fy in 2.0f64..50.0, cx in 0.0f64..8.0, cy in 0.0f64..6.0, seed in 0u64..1000
    ) {
        let (h, w) = (6, 8);
        let k = Intrinsics::new(fx, fy, cx, cy);
        let (kt, ki) = k_batch(k, 1);
        let depth: Vec<f32> = pseudo_random(h * w, seed).iter().map(|v| (0.5 + 50.0 * v) as f32).collect();
        let pts = backproject(tensor(depth.clone(), [1, 1, h, w]), ki);
        let (xy, z) = project(pts, kt);
        let grid: Vec<f64> = (0..h * w).map(|i| (i % w) as f64).chain((0..h * w).map(|i| (i / w) as f64)).collect();
        prop_assert!(max_abs_diff(&to_vec(xy), &grid) < tol::GEOMETRY_F32);
        prop_assert!(max_abs_diff(&to_vec(z), &depth.iter().map(|d| *d as f64).collect::<Vec<_>>()) < tol::GEOMETRY_F32 * 10.0);
    }
}
