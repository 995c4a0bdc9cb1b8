//! Robot files: the bundled ones load, and every invalid one is refused naming its field.

use tendonscope::model::Robot;

const GOOD: &str = "name: t\ntendons: 4\nlength_mm: 160.0\nouter_radius_mm: 6.0\ntendon_offset_mm: 3.5\nyoungs_modulus_mpa: 5.9\n";

#[test]
fn bundled_robots_load_with_paper_values() {
    for n in 3..=6 {
        let r = Robot::from_file(crate::crate_path(&format!(
            "calib/robots/paper-{n}-tendon.yaml"
        )))
        .unwrap();
        assert_eq!(r.tendons, n);
        assert_eq!(r, Robot::paper(n));
    }
    let d = Robot::from_file(crate::crate_path("calib/robot.yaml")).unwrap();
    assert_eq!(d.tendons, 4);
    let round = Robot::from_yaml_str(&d.to_yaml_string(), "round trip").unwrap();
    assert_eq!(round, d);
    // The capped catheter: its cap survives the round trip; the plain one has none.
    let capped =
        Robot::from_file(crate::crate_path("calib/robots/small-2.5mm-red-cap.yaml")).unwrap();
    assert_eq!(capped.tip_cap_mm, Some(2.0));
    let round = Robot::from_yaml_str(&capped.to_yaml_string(), "round trip").unwrap();
    assert_eq!(round, capped);
    let plain = Robot::from_file(crate::crate_path("calib/robots/small-2.5mm.yaml")).unwrap();
    assert_eq!(plain.tip_cap_mm, None);
}

#[test]
fn minimal_file_defaults() {
    let r = Robot::from_yaml_str(GOOD, "mem").unwrap();
    assert_eq!(r.inner_radius_mm, 0.0);
    assert!(r.tendon.is_none());
    let with_tendon = format!("{GOOD}tendon:\n  youngs_modulus_gpa: 48.9\n  diameter_mm: 0.3\n");
    let r = Robot::from_yaml_str(&with_tendon, "mem").unwrap();
    assert_eq!(r.tendon.unwrap().rest_length_mm, 160.0);
}

fn refused(text: &str, field: &str) {
    let e = Robot::from_yaml_str(text, "robot.yaml")
        .unwrap_err()
        .to_string();
    assert!(e.contains(field), "message {e:?} should name {field}");
}

#[test]
fn invalid_files_name_the_field() {
    refused(&GOOD.replace("length_mm: 160.0\n", ""), "length_mm");
    refused(&GOOD.replace("tendons: 4\n", ""), "tendons");
    refused(&format!("{GOOD}colour: red\n"), "colour");
    refused(&format!("{GOOD}tip_cap_mm: -2\n"), "tip_cap_mm");
    refused(&format!("{GOOD}tip_cap_mm: .nan\n"), "tip_cap_mm");
    refused(&GOOD.replace("tendons: 4", "tendons: 0"), "tendons");
    refused(
        &GOOD.replace("youngs_modulus_mpa: 5.9", "youngs_modulus_mpa: 0"),
        "youngs_modulus_mpa",
    );
    refused(
        &GOOD.replace("youngs_modulus_mpa: 5.9", "youngs_modulus_mpa: -2"),
        "youngs_modulus_mpa",
    );
    refused(
        &GOOD.replace("tendon_offset_mm: 3.5", "tendon_offset_mm: 6.0"),
        "tendon_offset_mm",
    );
    refused(
        &GOOD.replace("length_mm: 160.0", "length_mm: -1"),
        "length_mm",
    );
    refused(&format!("{GOOD}inner_radius_mm: 7\n"), "inner_radius_mm");
    refused(&GOOD.replace("tendons: 4", "tendons: four"), "tendons");
    refused(
        &format!("{GOOD}tendon:\n  youngs_modulus_gpa: 48.9\n"),
        "diameter_mm",
    );
    refused(
        &format!("{GOOD}tendon:\n  youngs_modulus_gpa: 0\n  diameter_mm: 0.3\n"),
        "tendon.youngs_modulus_gpa",
    );
    refused(
        &format!("{GOOD}tendon:\n  youngs_modulus_gpa: 48.9\n  diameter_mm: 0.3\n  stiffness: 2\n"),
        "stiffness",
    );
}

#[test]
fn missing_file_is_an_error_naming_it() {
    let e = Robot::from_file("/nonexistent/robot.yaml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/robot.yaml"), "{e}");
}

#[test]
fn limits_load_per_tendon_round_trip_and_bad_ones_name_their_field() {
    let text = format!(
        "{GOOD}limits:\n  max_tension_n: 12\n  min_tension_n: 0.05\n  tendons:\n    - tendon: 3\n      max_tension_n: 9\n      max_rate_n_per_s: 40\n"
    );
    let r = Robot::from_yaml_str(&text, "mem").unwrap();
    let l = &r.limits.per_tendon;
    assert_eq!(l[0].max_tension_n, Some(12.0));
    assert_eq!(l[2].max_tension_n, Some(9.0));
    assert_eq!(l[2].max_rate_n_per_s, Some(40.0));
    assert_eq!(l[2].min_tension_n, Some(0.05));
    assert_eq!(l[1].max_rate_n_per_s, None);
    assert_eq!(
        Robot::from_yaml_str(&r.to_yaml_string(), "round trip").unwrap(),
        r
    );
    // Without a block the file round-trips without one.
    let plain = Robot::from_yaml_str(GOOD, "mem").unwrap();
    assert!(plain.limits.is_empty() && !plain.to_yaml_string().contains("limits"));
    for (block, field) in [
        ("limits:\n  max_tension_n: .nan\n", "limits.max_tension_n"),
        (
            "limits:\n  tendons:\n    - tendon: 0\n",
            "limits.tendons[0].tendon",
        ),
        ("limits:\n  min_duration_s: -1\n", "limits.min_duration_s"),
    ] {
        let e = Robot::from_yaml_str(&format!("{GOOD}{block}"), "mem")
            .unwrap_err()
            .to_string();
        assert!(e.contains(&format!("`{field}`")), "{block}: {e}");
    }
    let typo =
        Robot::from_yaml_str(&format!("{GOOD}limits:\n  max_tension: 3\n"), "mem").unwrap_err();
    assert!(typo.to_string().contains("max_tension"), "{typo}");
}
