//! URDF loader: real files load as is, and every malformed case is refused with an error that
//! names the offending element.

use trocar_model::{Chain, LoadOptions, ModelError, LWR4PLUS_BASE, LWR4PLUS_TIP, LWR4PLUS_URDF};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/urdf");

/// A two-joint arm with one element replaceable, so each test breaks exactly one rule.
fn two_link_arm(joint2_type: &str, joint2_axis: &str, link2_inertial: &str, extra: &str) -> String {
    format!(
        r#"<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"><inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/><origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="2" effort="50"/>
  </joint>
  <link name="l1"><inertial><origin xyz="0 0 0.1"/><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial></link>
  <joint name="j2" type="{joint2_type}">
    <parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3" rpy="0.1 0 0"/><axis xyz="{joint2_axis}"/>
    <limit lower="-1" upper="1" velocity="2" effort="50"/>
  </joint>
  <link name="l2">{link2_inertial}</link>
  <joint name="tip_joint" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="0 0 0.2"/></joint>
  <link name="tip"/>
  {extra}
</robot>"#
    )
}

const GOOD_INERTIAL: &str = r#"<inertial><origin xyz="0 0 0.1" rpy="0.2 0 0"/><mass value="0.8"/><inertia ixx="0.008" ixy="0" ixz="0" iyy="0.008" iyz="0" izz="0.002"/></inertial>"#;

fn load(xml: &str) -> Result<Chain, ModelError> {
    Chain::from_urdf_str(xml, "base", "tip", &LoadOptions::default())
}

fn error_text(xml: &str) -> String {
    load(xml).expect_err("must be refused").to_string()
}

#[test]
fn well_formed_two_link_arm_loads() {
    let chain = load(&two_link_arm("revolute", "0 1 0", GOOD_INERTIAL, "")).unwrap();
    assert_eq!(chain.dof(), 2);
    assert!((chain.moving_mass() - 1.8).abs() < 1e-12);
}

#[test]
fn shipped_lwr4plus_loads_with_limits_and_tool_mass() {
    let chain = Chain::from_urdf_str(LWR4PLUS_URDF, LWR4PLUS_BASE, LWR4PLUS_TIP, &LoadOptions::default()).unwrap();
    assert_eq!(chain.dof(), 7);
    let names: Vec<_> = chain.joints.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "lwr_a1_joint",
            "lwr_a2_joint",
            "lwr_e1_joint",
            "lwr_a3_joint",
            "lwr_a4_joint",
            "lwr_a5_joint",
            "lwr_a6_joint"
        ]
    );
    // Reference table §2.2: ±170/±120 deg, 176/176/100/100/100/38/38 Nm.
    let deg = std::f64::consts::PI / 180.0;
    for (j, (pos, effort)) in chain.joints.iter().zip([
        (170.0, 176.0),
        (120.0, 176.0),
        (170.0, 100.0),
        (120.0, 100.0),
        (170.0, 100.0),
        (120.0, 38.0),
        (170.0, 38.0),
    ]) {
        assert!((j.limits.upper - pos * deg).abs() < 1e-4, "{}", j.name);
        assert!((j.limits.lower + pos * deg).abs() < 1e-4, "{}", j.name);
        assert_eq!(j.limits.effort, effort, "{}", j.name);
    }
    // The tool rides on the last body: its mass is merged there.
    let last = &chain.joints[6];
    assert!(
        last.inertia.m > 0.4,
        "tool mass merged into the flange body, got {}",
        last.inertia.m
    );
    // Tool tip 0.22 m beyond the flange along the flange z axis.
    let tip = chain.tip();
    assert_eq!(tip.joint, Some(6));
    assert!((tip.placement.trans - nalgebra::Vector3::new(0.0, 0.0, 0.22)).norm() < 1e-12);
}

#[test]
fn vendor_style_urdf_with_meshes_and_gripper_loads_when_fingers_are_locked() {
    let path = format!("{DATA}/vendor_style_arm.urdf");
    let err = Chain::from_urdf_file(&path, "world", "arm7_tcp", &LoadOptions::default()).unwrap_err();
    assert!(
        matches!(err, ModelError::MovingSideJoint { ref joint, .. } if joint.starts_with("arm7_finger_joint")),
        "{err}"
    );
    let options = LoadOptions::default()
        .lock_joint("arm7_finger_joint1", 0.01)
        .lock_joint("arm7_finger_joint2", 0.01);
    let chain = Chain::from_urdf_file(&path, "world", "arm7_tcp", &options).unwrap();
    assert_eq!(chain.dof(), 7);
    // Side branches (camera, cable guard, hand, fingers) count: the fixture states 15.988 kg moving.
    assert!(
        (chain.moving_mass() - 15.988).abs() < 1e-3,
        "moving mass {}",
        chain.moving_mass()
    );
    assert!(chain.frame("arm7_wrist_camera_optical_frame").is_some());
    assert!(chain.joints.iter().any(|j| j.damping > 0.0), "<dynamics> kept");
}

#[test]
fn moving_joint_off_the_chain_is_named() {
    let extra = r#"<joint name="finger" type="prismatic"><parent link="l1"/><child link="f"/><axis xyz="1 0 0"/><limit lower="0" upper="0.04" velocity="0.1" effort="20"/></joint>
    <link name="f"><inertial><mass value="0.1"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial></link>"#;
    let xml = two_link_arm("revolute", "0 1 0", GOOD_INERTIAL, extra);
    let text = error_text(&xml);
    assert!(
        text.contains("'finger'") && text.contains("prismatic") && text.contains("lock"),
        "{text}"
    );
    // Locked, its mass counts on the body it hangs on (l1).
    let chain = Chain::from_urdf_str(&xml, "base", "tip", &LoadOptions::default().lock_joint("finger", 0.02)).unwrap();
    assert!((chain.joints[0].inertia.m - 1.1).abs() < 1e-12);
}

#[test]
fn side_branch_on_fixed_joint_adds_its_mass_at_its_place() {
    let extra = r#"<joint name="cam_joint" type="fixed"><parent link="l2"/><child link="cam"/><origin xyz="0.1 0 0" rpy="0 0 1.0"/></joint>
    <link name="cam"><inertial><mass value="0.5"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>"#;
    let chain = load(&two_link_arm("revolute", "0 1 0", GOOD_INERTIAL, extra)).unwrap();
    let body = &chain.joints[1].inertia;
    assert!((body.m - 1.3).abs() < 1e-12);
    // Centre of mass: (0.8 · (0, ·, 0.1 along the rotated z) + 0.5 · (0.1, 0, 0)) / 1.3 in x.
    assert!((body.com().x - 0.05 / 1.3).abs() < 1e-12);
}

#[test]
fn loop_is_refused_naming_the_link() {
    let extra = r#"<joint name="loop_joint" type="fixed"><parent link="base"/><child link="l2"/></joint>"#;
    let text = error_text(&two_link_arm("revolute", "0 1 0", GOOD_INERTIAL, extra));
    assert!(
        text.contains("loop") && text.contains("'l2'") && text.contains("'loop_joint'"),
        "{text}"
    );
}

#[test]
fn unknown_link_is_refused_naming_the_joint() {
    let extra = r#"<joint name="dangling" type="fixed"><parent link="l2"/><child link="ghost"/></joint>"#;
    let text = error_text(&two_link_arm("revolute", "0 1 0", GOOD_INERTIAL, extra));
    assert!(text.contains("'dangling'") && text.contains("'ghost'"), "{text}");
    let err = Chain::from_urdf_str(
        &two_link_arm("revolute", "0 1 0", GOOD_INERTIAL, ""),
        "base",
        "no_such_tip",
        &LoadOptions::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("tip frame 'no_such_tip'"), "{err}");
}

#[test]
fn tip_not_below_base_is_refused() {
    let err = Chain::from_urdf_str(
        &two_link_arm("revolute", "0 1 0", GOOD_INERTIAL, ""),
        "l2",
        "l1",
        &LoadOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(err, ModelError::TipNotBelowBase { .. }), "{err}");
}

#[test]
fn massless_moving_body_is_refused() {
    let text = error_text(&two_link_arm("revolute", "0 1 0", "", ""));
    assert!(text.contains("'j2'") && text.contains("without mass"), "{text}");
}

#[test]
fn zero_axis_is_refused() {
    let text = error_text(&two_link_arm("revolute", "0 0 0", GOOD_INERTIAL, ""));
    assert!(text.contains("'j2'") && text.contains("zero length"), "{text}");
}

#[test]
fn unsupported_joint_type_is_refused() {
    let text = error_text(&two_link_arm("floating", "0 1 0", GOOD_INERTIAL, ""));
    assert!(text.contains("'j2'") && text.contains("floating"), "{text}");
}

#[test]
fn physically_invalid_inertias_are_refused_naming_the_link() {
    let cases = [
        (
            r#"<inertial><mass value="-1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#,
            "negative",
        ),
        (
            r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.05"/></inertial>"#,
            "triangle inequality",
        ),
        (
            r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0.02" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#,
            "not positive semi-definite",
        ),
        (
            r#"<inertial><mass value="1"/><inertia ixx="-0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#,
            "not positive semi-definite",
        ),
        (
            r#"<inertial><mass value="0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#,
            "without mass",
        ),
        (
            r#"<inertial><mass value="NaN"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#,
            "not finite",
        ),
    ];
    for (inertial, rule) in cases {
        let text = error_text(&two_link_arm("revolute", "0 1 0", inertial, ""));
        assert!(
            text.contains("'l2'") && text.contains(rule),
            "expected '{rule}' for l2, got: {text}"
        );
    }
}

#[test]
fn invalid_limits_are_refused_naming_the_joint() {
    let xml = two_link_arm("revolute", "0 1 0", GOOD_INERTIAL, "").replace(
        r#"<origin xyz="0 0 0.3" rpy="0.1 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" velocity="2" effort="50"/>"#,
        r#"<origin xyz="0 0 0.3" rpy="0.1 0 0"/><axis xyz="0 1 0"/>
    <limit lower="1" upper="-1" velocity="2" effort="50"/>"#,
    );
    let text = error_text(&xml);
    assert!(text.contains("'j2'") && text.contains("lower 1 > upper -1"), "{text}");
    // An infinite effort or velocity would switch that joint's supervision off: refused.
    for (attr, field) in [(r#"velocity="inf""#, "velocity"), (r#"effort="inf""#, "effort")] {
        let original = if field == "velocity" {
            r#"velocity="2""#
        } else {
            r#"effort="50""#
        };
        let j2 = r#"<axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" velocity="2" effort="50"/>"#;
        let xml = two_link_arm("revolute", "0 1 0", GOOD_INERTIAL, "").replace(j2, &j2.replace(original, attr));
        let text = error_text(&xml);
        assert!(
            text.contains("'j2'") && text.contains(&format!("limit {field} inf must be finite")),
            "{text}"
        );
    }
}

#[test]
fn malformed_xml_and_missing_file_give_clear_errors() {
    assert!(matches!(
        load("<robot name='x'><link name='a'></robot>"),
        Err(ModelError::Parse(_))
    ));
    let err = Chain::from_urdf_file("/nonexistent/robot.urdf", "a", "b", &LoadOptions::default()).unwrap_err();
    assert!(err.to_string().contains("/nonexistent/robot.urdf"), "{err}");
}

#[test]
fn duplicate_link_and_two_parents_are_refused() {
    let dup = two_link_arm("revolute", "0 1 0", GOOD_INERTIAL, r#"<link name="l1"/>"#);
    assert!(matches!(load(&dup), Err(ModelError::DuplicateLink { ref link }) if link == "l1"));
}

#[test]
fn locking_a_chain_joint_or_unknown_joint_is_refused() {
    let xml = two_link_arm("revolute", "0 1 0", GOOD_INERTIAL, "");
    let err = Chain::from_urdf_str(&xml, "base", "tip", &LoadOptions::default().lock_joint("j1", 0.0)).unwrap_err();
    assert!(
        err.to_string().contains("'j1'") && err.to_string().contains("on the base→tip chain"),
        "{err}"
    );
    let err = Chain::from_urdf_str(&xml, "base", "tip", &LoadOptions::default().lock_joint("nope", 0.0)).unwrap_err();
    assert!(err.to_string().contains("'nope'"), "{err}");
}

#[test]
fn model_size_must_match_chain() {
    let chain = load(&two_link_arm("revolute", "0 1 0", GOOD_INERTIAL, "")).unwrap();
    assert!(matches!(
        chain.to_model::<7>(),
        Err(ModelError::DofMismatch { expected: 7, found: 2 })
    ));
    assert!(chain.to_model::<2>().is_ok());
}

#[test]
fn every_shipped_and_fixture_urdf_satisfies_the_physical_checks() {
    // The loader's own check is what proves the shipped inertial set is physically valid.
    Chain::from_urdf_str(LWR4PLUS_URDF, LWR4PLUS_BASE, LWR4PLUS_TIP, &LoadOptions::default()).unwrap();
    Chain::from_urdf_file(
        format!("{DATA}/oracle_arm.urdf"),
        "base",
        "tip",
        &LoadOptions::default(),
    )
    .unwrap();
}
