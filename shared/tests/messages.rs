//! Messages: constant encoded size, bincode round trip, and `validate()` rejecting NaN/Inf,
//! out-of-range values and unknown codes — for every type.

use proptest::prelude::*;
use trocar_shared::messages::{decode, encode, encoded_len, MAX_PAYLOAD_LEN};
use trocar_shared::sample::Example;
use trocar_shared::*;

fn published<T: Example>(n: u64) -> T {
    T::example(n).stamped(n + 1, 1_000 + n)
}

fn for_all_types(f: &mut dyn FnMut(MessageKind)) {
    for kind in MessageKind::ALL {
        f(*kind);
    }
}

#[test]
fn every_example_validates_and_round_trips_with_constant_length() {
    for_all_types(&mut |kind| {
        with_message_type!(kind, T => {
            let len = encoded_len::<T>();
            assert!(len <= MAX_PAYLOAD_LEN, "{kind:?} fits MAX_PAYLOAD_LEN");
            for n in 0..200 {
                let msg: T = published(n);
                msg.validate().unwrap_or_else(|e| panic!("{kind:?} example {n}: {e}"));
                let mut buf = [0u8; MAX_PAYLOAD_LEN];
                let written = encode(&msg, &mut buf).unwrap();
                assert_eq!(written, len, "{kind:?}: encoded size is constant");
                assert_eq!(decode::<T>(&buf[..written]).unwrap(), msg);
                assert!(decode::<T>(&buf[..written - 1]).is_err(), "{kind:?}: short input rejected");
            }
        })
    });
    assert_eq!(
        encoded_len::<TaskPath>(),
        16 + 8 + 16 + 24 * trocar_shared::messages::MAX_PATH_POINTS
    );
}

#[test]
fn unpublished_messages_are_rejected_by_their_header() {
    for_all_types(&mut |kind| {
        with_message_type!(kind, T => {
            let e = T::example(3).validate().unwrap_err();
            assert_eq!(e.field, "header.seq", "{kind:?}");
        })
    });
}

#[test]
fn nan_infinity_and_out_of_range_values_name_the_field() {
    let base: TrocarEstimate = published(1);
    let cases: Vec<(TrocarEstimate, &str)> = vec![
        (
            TrocarEstimate {
                position_m: [0.0, f64::NAN, 0.0],
                ..base
            },
            "position_m[1]",
        ),
        (
            TrocarEstimate {
                velocity_mps: [f64::INFINITY, 0.0, 0.0],
                ..base
            },
            "velocity_mps[0]",
        ),
        (
            TrocarEstimate {
                position_m: [0.0, 0.0, 3.5],
                ..base
            },
            "position_m[2]",
        ),
        (
            TrocarEstimate {
                position_std_m: [-0.001, 0.0, 0.0],
                ..base
            },
            "position_std_m[0]",
        ),
        (
            TrocarEstimate {
                reprojection_error_px: f64::NEG_INFINITY,
                ..base
            },
            "reprojection_error_px",
        ),
        (
            TrocarEstimate {
                markers_used: 5_000,
                ..base
            },
            "markers_used",
        ),
        (TrocarEstimate { status: 0, ..base }, "status"),
        (TrocarEstimate { capture_ns: 0, ..base }, "capture_ns"),
        (
            TrocarEstimate {
                breathing: messages::BreathingModel {
                    kind: 9,
                    ..published::<TrocarEstimate>(1).breathing
                },
                ..base
            },
            "breathing.kind",
        ),
        (
            TrocarEstimate {
                breathing: messages::BreathingModel {
                    omega_rad_s: f64::INFINITY,
                    ..published::<TrocarEstimate>(1).breathing
                },
                ..base
            },
            "breathing",
        ),
    ];
    for (msg, field) in cases {
        assert_eq!(msg.validate().unwrap_err().field, field);
    }

    let mut path: TaskPath = published(10);
    path.points_m[0][2] = f64::NAN;
    assert_eq!(path.validate().unwrap_err().field, "points_m[i][2]");
    let mut path: TaskPath = published(10);
    path.points_m[messages::MAX_PATH_POINTS - 1] = [1.0, 0.0, 0.0];
    assert_eq!(path.validate().unwrap_err().field, "points_m[point_count..]");
    let mut path: TaskPath = published(10);
    path.point_count = 0;
    assert_eq!(path.validate().unwrap_err().field, "point_count");

    let t: ControlTelemetry = published(2);
    assert_eq!(
        ControlTelemetry {
            swivel_angle_rad: 4.0,
            ..t
        }
        .validate()
        .unwrap_err()
        .field,
        "swivel_angle_rad"
    );
    assert_eq!(
        ControlTelemetry {
            rcm_error_m: -1e-3,
            ..t
        }
        .validate()
        .unwrap_err()
        .field,
        "rcm_error_m"
    );
    assert_eq!(
        ControlTelemetry { safety: 99, ..t }.validate().unwrap_err().field,
        "safety"
    );
    assert_eq!(
        ControlTelemetry { reserved: 1, ..t }.validate().unwrap_err().field,
        "reserved"
    );
    assert_eq!(
        ControlTelemetry {
            tip_desired_m: [f64::NAN; 3],
            ..t
        }
        .validate()
        .unwrap_err()
        .field,
        "tip_desired_m[0]"
    );

    let m: MasterState = published(3);
    assert_eq!(MasterState { clutch: 2, ..m }.validate().unwrap_err().field, "clutch");
    assert_eq!(
        MasterState { buttons: 0x100, ..m }.validate().unwrap_err().field,
        "buttons"
    );
    assert_eq!(
        MasterState {
            velocity_mps: [0.0, 0.0, 9.0],
            ..m
        }
        .validate()
        .unwrap_err()
        .field,
        "velocity_mps[2]"
    );

    let c: Command = published(4);
    assert_eq!(Command { command: 0, ..c }.validate().unwrap_err().field, "command");
    assert_eq!(
        Command { request_id: 0, ..c }.validate().unwrap_err().field,
        "request_id"
    );
    let r: Reply = published(5);
    assert_eq!(Reply { result: 7, ..r }.validate().unwrap_err().field, "result");
}

#[test]
fn codes_round_trip_and_zero_is_never_valid() {
    for k in MessageKind::ALL {
        assert_eq!(MessageKind::from_code(k.code()), Some(*k));
        assert_eq!(MessageKind::from_name(k.name()), Some(*k));
    }
    assert!(EstimateStatus::from_code(0).is_none());
    assert!(ControllerKind::from_code(0).is_none());
    assert!(Mode::from_code(0).is_none());
    assert!(CommandKind::from_code(0).is_none());
}

proptest! {
    #[test]
    fn any_non_finite_float_in_a_trocar_estimate_is_rejected(
        which in 0usize..10,
        bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
        n in 0u64..1000,
    ) {
        let mut msg: TrocarEstimate = published(n);
        match which {
            0..=2 => msg.position_m[which] = bad,
            3..=5 => msg.velocity_mps[which - 3] = bad,
            6..=8 => msg.position_std_m[which - 6] = bad,
            _ => msg.reprojection_error_px = bad,
        }
        prop_assert!(msg.validate().is_err());
    }

    #[test]
    fn master_state_round_trips_any_values(p in prop::array::uniform3(any::<f64>()), clutch in any::<u32>(), buttons in any::<u32>()) {
        let msg = MasterState { position_m: p, clutch, buttons, ..published(1) };
        let mut buf = [0u8; MAX_PAYLOAD_LEN];
        let n = encode(&msg, &mut buf).unwrap();
        prop_assert_eq!(n, encoded_len::<MasterState>());
        let back: MasterState = decode(&buf[..n]).unwrap();
        // Bit-exact (NaN != NaN, so compare bits).
        prop_assert_eq!(back.position_m.map(f64::to_bits), p.map(f64::to_bits));
        prop_assert_eq!((back.clutch, back.buttons), (clutch, buttons));
    }
}
