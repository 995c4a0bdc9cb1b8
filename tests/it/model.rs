//! The load model against MODEL-NOTES.md's worked values and independent checks
//! (pseudo-inverse of the equilibrium equations, numeric differentiation).

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tendonscope::model::*;

fn model(n: usize) -> LoadModel {
    LoadModel::new(Robot::paper(n))
}

fn assert_close(got: &[f64], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= tol,
            "{what}: T_{} = {g}, want {w} (±{tol})",
            i + 1
        );
    }
}

#[test]
fn derived_section_constants_match_notes() {
    let r = Robot::paper(4);
    assert!((r.area_mm2() - 113.097).abs() < 1e-3);
    assert!((r.second_moment_mm4() - 1017.876).abs() < 1e-3);
    assert!((r.axial_stiffness_n() - 667.274).abs() < 1e-3);
    // EI = 6.00547e-3 N·m² = 6005.47 N·mm².
    assert!((r.bending_stiffness_nmm2() - 6005.47).abs() < 1e-2);
}

#[test]
fn worked_values_from_model_notes() {
    // (n, θ, ϕ, Lc or None for the worst-case no-slack length, tensions)
    let cases: [(usize, f64, f64, Option<f64>, &[f64]); 5] = [
        (3, 30.0, 0.0, None, &[7.4868, 1.8717, 1.8717]),
        (4, 30.0, 0.0, None, &[5.6151, 2.8075, 0.0000, 2.8075]),
        (
            4,
            50.0,
            30.0,
            Some(157.0),
            &[7.1802, 5.4675, -0.9245, 0.7882],
        ),
        (
            6,
            10.0,
            200.0,
            Some(159.5),
            &[-0.2387, -0.1304, 0.4559, 0.9338, 0.8255, 0.2392],
        ),
        (
            5,
            45.0,
            72.0,
            None,
            &[4.4102, 6.7381, 4.4102, 0.6434, 0.6434],
        ),
    ];
    for (n, th, ph, lc, want) in cases {
        let m = model(n);
        let lc = match lc {
            Some(l) => l,
            None => {
                let ns = m
                    .no_slack(th.to_radians(), ph.to_radians(), SlackRule::WorstCase)
                    .unwrap();
                ns.length_mm
            }
        };
        let t = m
            .tensions(&Configuration::from_degrees(th, ph, lc))
            .unwrap();
        assert_close(&t, want, 1e-3, &format!("n={n} θ={th} ϕ={ph}"));
    }
    // The worst-case lengths printed in the notes.
    let l3 = model(3)
        .no_slack(30f64.to_radians(), 0.0, SlackRule::WorstCase)
        .unwrap()
        .length_mm;
    assert!((l3 - 157.3072).abs() < 1e-3, "{l3}");
    let l5 = model(5)
        .no_slack(45f64.to_radians(), 72f64.to_radians(), SlackRule::WorstCase)
        .unwrap()
        .length_mm;
    assert!((l5 - 155.9608).abs() < 1e-3, "{l5}");
}

#[test]
fn exact_no_slack_lengths_from_model_notes() {
    let l = model(3)
        .no_slack(30f64.to_radians(), 0.0, SlackRule::Exact)
        .unwrap()
        .length_mm;
    assert!((l - 158.6536).abs() < 1e-3, "{l}");
    let l = model(4)
        .no_slack(30f64.to_radians(), 20f64.to_radians(), SlackRule::Exact)
        .unwrap()
        .length_mm;
    assert!((l - 157.4696).abs() < 1e-3, "{l}");
}

fn random_q(rng: &mut ChaCha8Rng) -> Configuration {
    Configuration {
        theta_rad: rng.gen_range(0.0..std::f64::consts::FRAC_PI_2),
        phi_rad: rng.gen_range(0.0..std::f64::consts::TAU),
        length_mm: rng.gen_range(150.0..162.0),
    }
}

#[test]
fn equals_pseudo_inverse_and_equilibrium_holds() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for n in 3..=12 {
        let m = model(n);
        let r = m.robot().clone();
        for _ in 0..50 {
            let q = random_q(&mut rng);
            let t = m.tensions(&q).unwrap();
            // Equilibrium equations (eq. 9, pull-positive) as A T = b.
            let a = DMatrix::from_fn(3, n, |row, i| {
                let alpha = q.phi_rad - r.tendon_angle_rad(i);
                match row {
                    0 => r.tendon_offset_mm * alpha.cos(),
                    1 => alpha.sin(),
                    _ => 1.0,
                }
            });
            let b = DVector::from_vec(vec![
                r.bending_stiffness_nmm2() * q.theta_rad / r.length_mm,
                0.0,
                r.axial_stiffness_n() * (r.length_mm - q.length_mm) / r.length_mm,
            ]);
            let tv = DVector::from_vec(t.clone());
            let resid = &a * &tv - &b;
            assert!(
                resid.amax() < 1e-9 * b.amax().max(1.0),
                "n={n}: equilibrium residual {resid}"
            );
            let pinv = a.clone().pseudo_inverse(1e-12).unwrap();
            let tmin = pinv * &b;
            for i in 0..n {
                assert!(
                    (tmin[i] - t[i]).abs() < 1e-9,
                    "n={n} T_{i}: {} vs pinv {}",
                    t[i],
                    tmin[i]
                );
            }
            // Forward statics returns the configuration.
            let back = m.configuration(&t).unwrap();
            assert!((back.theta_rad - q.theta_rad).abs() < 1e-12);
            assert!((back.length_mm - q.length_mm).abs() < 1e-9);
            if q.theta_rad > 1e-6 {
                let dphi = (back.phi_rad - q.phi_rad).sin().abs();
                assert!(dphi < 1e-9, "n={n} ϕ {} vs {}", back.phi_rad, q.phi_rad);
            }
        }
    }
}

#[test]
fn planar_robots_round_trip_and_refuse_off_plane() {
    let m2 = model(2);
    for phi in [0.0, 180.0] {
        let q = Configuration::from_degrees(40.0, phi, 158.0);
        let t = m2.tensions(&q).unwrap();
        let back = m2.configuration(&t).unwrap();
        assert!((back.theta_deg() - 40.0).abs() < 1e-9 && (back.phi_deg() - phi).abs() < 1e-9);
        assert!((back.length_mm - 158.0).abs() < 1e-9);
    }
    let e = m2
        .tensions(&Configuration::from_degrees(40.0, 30.0, 158.0))
        .unwrap_err();
    assert!(
        matches!(e, ModelError::Unreachable { tendons: 2, .. }),
        "{e}"
    );
    // Straight is reachable at any ϕ.
    assert!(m2
        .tensions(&Configuration::from_degrees(0.0, 30.0, 158.0))
        .is_ok());

    let m1 = model(1);
    let ns = m1
        .no_slack(20f64.to_radians(), 0.0, SlackRule::WorstCase)
        .unwrap();
    let r = m1.robot();
    let want_len = r.length_mm
        - r.second_moment_mm4() * 20f64.to_radians() / (r.area_mm2() * r.tendon_offset_mm);
    assert!((ns.length_mm - want_len).abs() < 1e-12);
    let back = m1.configuration(&ns.tensions_n).unwrap();
    assert!((back.theta_deg() - 20.0).abs() < 1e-9 && (back.length_mm - want_len).abs() < 1e-9);
    assert!(matches!(
        m1.tensions(&Configuration::from_degrees(20.0, 0.0, 150.0)),
        Err(ModelError::Unreachable { tendons: 1, .. })
    ));
    assert!(matches!(
        m1.tensions(&Configuration::from_degrees(20.0, 90.0, want_len)),
        Err(ModelError::Unreachable { tendons: 1, .. })
    ));
}

#[test]
fn invalid_inputs_are_refused() {
    let m = model(4);
    assert!(matches!(
        m.tensions(&Configuration::from_degrees(-5.0, 0.0, 158.0)),
        Err(ModelError::InvalidInput { field: "theta", .. })
    ));
    assert!(matches!(
        m.tensions(&Configuration::from_degrees(5.0, f64::NAN, 158.0)),
        Err(ModelError::InvalidInput { field: "phi", .. })
    ));
    assert!(matches!(
        m.tensions(&Configuration::from_degrees(5.0, 0.0, 0.0)),
        Err(ModelError::InvalidInput {
            field: "length_mm",
            ..
        })
    ));
}

#[test]
fn jacobian_matches_numeric_differentiation() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for n in [2usize, 3, 4, 5, 8, 12] {
        let m = model(n);
        for _ in 0..20 {
            let mut q = random_q(&mut rng);
            if n == 2 {
                q.phi_rad = 0.0;
            }
            let j = m.jacobian(&q);
            let h = 1e-6;
            let diff = |f: &dyn Fn(f64) -> Configuration| -> Vec<f64> {
                let p = m.tensions(&f(h)).unwrap();
                let mm = m.tensions(&f(-h)).unwrap();
                p.iter()
                    .zip(&mm)
                    .map(|(a, b)| (a - b) / (2.0 * h))
                    .collect()
            };
            let dt = diff(&|d| Configuration {
                theta_rad: q.theta_rad + d,
                ..q
            });
            let dl = diff(&|d| Configuration {
                length_mm: q.length_mm + d,
                ..q
            });
            assert_close(&j.dtension_dtheta_n_per_rad, &dt, 1e-5, "dT/dθ");
            assert_close(&j.dtension_dlength_n_per_mm, &dl, 1e-5, "dT/dLc");
            if n >= 3 {
                let dp = diff(&|d| Configuration {
                    phi_rad: q.phi_rad + d,
                    ..q
                });
                assert_close(&j.dtension_dphi_n_per_rad, &dp, 1e-5, "dT/dϕ");
            }
        }
    }
    // MODEL-NOTES: ≈ 1.04 N/mm and ≈ 0.094 N/deg for the 4-tendon catheter.
    let j = model(4).jacobian(&Configuration::from_degrees(30.0, 0.0, 157.0));
    assert!((j.dtension_dlength_n_per_mm[0] + 1.0426).abs() < 1e-3);
    assert!((j.dtension_dtheta_n_per_rad[0].to_radians() - 0.0936).abs() < 1e-3);
}

#[test]
fn slack_rules_hold_their_promises() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for n in 2..=12 {
        let m = model(n);
        for _ in 0..40 {
            let theta = rng.gen_range(0.01..std::f64::consts::FRAC_PI_2);
            let phi = if n == 2 {
                0.0
            } else {
                rng.gen_range(0.0..std::f64::consts::TAU)
            };
            let worst = m.no_slack(theta, phi, SlackRule::WorstCase).unwrap();
            let exact = m.no_slack(theta, phi, SlackRule::Exact).unwrap();
            let peak = |t: &[f64]| t.iter().cloned().fold(f64::MIN, f64::max);
            let least = |t: &[f64]| t.iter().cloned().fold(f64::MAX, f64::min);
            assert!(
                least(&worst.tensions_n) >= -1e-9 * peak(&worst.tensions_n),
                "worst-case negative"
            );
            assert!(
                least(&exact.tensions_n).abs() <= 1e-9 * peak(&exact.tensions_n),
                "exact least not 0: {:?}",
                exact.tensions_n
            );
            assert!(
                exact.length_mm >= worst.length_mm - 1e-12,
                "exact shorter than worst"
            );
            assert!(peak(&exact.tensions_n) <= peak(&worst.tensions_n) + 1e-12);
            let pre = m
                .no_slack(theta, phi, SlackRule::Preload { min_tension_n: 0.5 })
                .unwrap();
            assert!(
                (least(&pre.tensions_n) - 0.5).abs() < 1e-9,
                "{:?}",
                pre.tensions_n
            );
            // Peak under the paper's algorithm is C_F γ (eq. 28).
            let r = m.robot();
            let cf = 2.0 * r.bending_stiffness_nmm2() / (r.length_mm * r.tendon_offset_mm);
            if n != 2 {
                // For n ≥ 3 the peak reaches C_F γ only when a tendon lies in the plane.
                assert!(peak(&worst.tensions_n) <= cf * design_gamma(n, theta) + 1e-9);
            } else {
                assert!((peak(&worst.tensions_n) - cf * design_gamma(n, theta)).abs() < 1e-9);
            }
        }
    }
}

#[test]
fn stretch_and_actuator_displacements() {
    let m = model(4);
    let q = Configuration::from_degrees(30.0, 0.0, 157.3072);
    let t = m.tensions(&q).unwrap();
    let d = m.stretch_mm(&t).unwrap();
    // δ = T L / (E A): 5.6151 N · 160 mm / (48900 MPa · π 0.15² mm²).
    let at = std::f64::consts::PI * 0.15f64.powi(2);
    assert!((d[0] - 5.6151 * 160.0 / (48900.0 * at)).abs() < 1e-4);
    let la = m.actuator_displacements_mm(&q).unwrap();
    let want0 = 160.0 - 157.3072 + 3.5 * 30f64.to_radians() + d[0];
    assert!((la[0] - want0).abs() < 1e-4, "{la:?}");
    // Tendon 3 opposite the bend lets out tendon: Ra θ cos 180° = −1.83 mm.
    assert!((la[2] - (160.0 - 157.3072 - 3.5 * 30f64.to_radians() + d[2])).abs() < 1e-4);
    let mut no_tendon = Robot::paper(4);
    no_tendon.tendon = None;
    assert!(matches!(
        LoadModel::new(no_tendon).stretch_mm(&t),
        Err(ModelError::NoTendonMaterial { .. })
    ));
}

#[test]
fn kinematics_is_smooth_at_straight_and_exact_when_bent() {
    // Straight: the tip is Lc along z.
    let q0 = Configuration::from_degrees(0.0, 37.0, 160.0);
    let (tip, tan) = tip_pose(&q0);
    assert!((tip - nalgebra::Vector3::new(0.0, 0.0, 160.0)).norm() < 1e-12);
    assert!((tan - nalgebra::Vector3::z()).norm() < 1e-12);
    // Tiny bend: continuous with the straight limit, and with the closed form.
    for th in [1e-9, 1e-5, 1e-3, 0.5, 1.5] {
        let q = Configuration {
            theta_rad: th,
            phi_rad: 0.3,
            length_mm: 150.0,
        };
        let (tip, tan) = tip_pose(&q);
        let r = 150.0 / th;
        let radial = r * (1.0 - th.cos());
        let axial = r * th.sin();
        let want = nalgebra::Vector3::new(radial * 0.3f64.cos(), radial * 0.3f64.sin(), axial);
        assert!(
            (tip - want).norm() < 1e-6 * 150.0,
            "θ={th}: {tip} vs {want}"
        );
        assert!((tan.norm() - 1.0).abs() < 1e-12);
        assert!((tan.z - th.cos()).abs() < 1e-12);
        // Arc length: sum of chords approaches Lc.
        let pts: Vec<_> = (0..=1000)
            .map(|i| arc_point(&q, 150.0 * i as f64 / 1000.0))
            .collect();
        let len: f64 = pts.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        assert!((len - 150.0).abs() < 1e-3, "{len}");
    }
}

#[test]
fn design_study_n2_equals_n4() {
    let r = Robot::paper(4);
    let thetas: Vec<f64> = (0..=90).map(|d| d as f64).collect();
    let rows = design_table(&r, 2..=12, &thetas);
    for t in &thetas {
        let g2 = rows
            .iter()
            .find(|x| x.tendons == 2 && x.theta_deg == *t)
            .unwrap();
        let g4 = rows
            .iter()
            .find(|x| x.tendons == 4 && x.theta_deg == *t)
            .unwrap();
        assert!((g2.gamma - g4.gamma).abs() < 1e-15);
        assert!((g2.gamma - t.to_radians() / 2.0).abs() < 1e-15);
    }
    // γ decreases with n for n ≥ 3, and n = 3 is the highest of all.
    let at90 = |n| {
        rows.iter()
            .find(|x| x.tendons == n && x.theta_deg == 90.0)
            .unwrap()
            .gamma
    };
    assert!((at90(3) - 2.0 * std::f64::consts::FRAC_PI_2 / 3.0).abs() < 1e-12);
    for n in 3..12 {
        assert!(at90(n) > at90(n + 1));
    }
}
