//! `PickableCamera::pick` on the simulated camera: the matched instance is removed, the rest
//! re-settle deterministically, the next frame shows the new tote; refusals are typed; and
//! cameras that cannot simulate refuse with `Unsupported`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // helpers of tests: a failure is a test failure

use std::time::Duration;

use glint::camera::replay::{ReplayCamera, ReplayConfig};
use glint::camera::sim::{SimCamera, SimCameraParams, SimToteMode};
use glint::camera::{
    act_out_pick, Camera, CameraError, PickRefusal, PickRequest, PickTarget, PickableCamera,
};

const PART: &str = "zigzag";

fn camera(count: usize, mode: SimToteMode, refill: bool) -> SimCamera {
    let mut params = SimCameraParams {
        seed: 3,
        frame_interval: Duration::from_millis(1),
        tote_mode: mode,
        refill_when_empty: refill,
        ..SimCameraParams::default()
    };
    params.scene.drop.instance_count_min = count;
    params.scene.drop.instance_count_max = count;
    SimCamera::new(glint::parts::by_name(PART).unwrap().mesh, PART, params)
}

fn refusal(e: CameraError) -> PickRefusal {
    match e {
        CameraError::PickRefused(r) => r,
        other => panic!("expected a refusal, got {other}"),
    }
}

#[test]
fn sim_pick_removes_the_nearest_instance_and_resettles() {
    let mut cam = camera(3, SimToteMode::Persistent, true);
    let by_index = PickRequest { target: PickTarget::SimInstance { index: 0 } };
    assert!(matches!(cam.pick(&by_index), Err(CameraError::InvalidState { .. })));
    cam.open().unwrap();
    cam.start().unwrap();
    let before = cam.next_frame(Duration::from_secs(60)).unwrap().unwrap();
    let again = cam.next_frame(Duration::from_secs(60)).unwrap().unwrap();
    assert_eq!(before.rgb, again.rgb, "the tote only changes through picks");
    let gt = cam.ground_truth().unwrap();
    assert_eq!(gt.len(), 3);

    // Refusals leave the tote alone.
    let far = [9.0, 9.0, 9.0];
    let req = |at: [f64; 3], tol: f64| PickRequest {
        target: PickTarget::CameraPosition { cam_t_obj_m: at, tolerance_m: tol },
    };
    assert!(
        matches!(refusal(cam.pick(&req(far, 0.02)).unwrap_err()), PickRefusal::NoInstanceNear { tolerance_m, .. } if tolerance_m == 0.02)
    );
    assert!(matches!(
        refusal(cam.pick(&req([f64::NAN; 3], 0.02)).unwrap_err()),
        PickRefusal::InvalidRequest(_)
    ));
    assert!(matches!(
        refusal(cam.pick(&req(far, 0.0)).unwrap_err()),
        PickRefusal::InvalidRequest(_)
    ));
    let bad = PickRequest { target: PickTarget::SimInstance { index: 3 } };
    assert_eq!(
        refusal(cam.pick(&bad).unwrap_err()),
        PickRefusal::InstanceIndex { index: 3, count: 3 }
    );
    assert_eq!(cam.ground_truth().unwrap(), gt);

    // A pick 5 mm off instance 1 removes instance 1.
    let t = gt[1].translation.vector;
    let out = cam.pick(&req([t.x + 0.005, t.y, t.z], 0.02)).unwrap();
    assert_eq!((out.removed_index, out.instances_before, out.instances_after), (1, 3, 2));
    assert!((out.match_distance_m - 0.005).abs() < 1e-9);
    assert!(out.settle.at_rest && !out.refilled);
    let after = cam.ground_truth().unwrap();
    let moved = [(&gt[0], &after[0]), (&gt[2], &after[1])]
        .iter()
        .map(|(a, b)| (a.translation.vector - b.translation.vector).norm())
        .fold(0.0, f64::max);
    assert!((moved - out.settle.max_displacement_m).abs() < 1e-12, "{moved}");
    let next = cam.next_frame(Duration::from_secs(60)).unwrap().unwrap();
    assert_ne!(next.rgb, before.rgb, "the next frame shows the tote after the pick");
    assert_eq!(next.frame_counter, 2);

    // Same seed, same pick → same physics.
    let mut twin = camera(3, SimToteMode::Persistent, true);
    twin.open().unwrap();
    let twin_out =
        twin.pick(&PickRequest { target: PickTarget::SimInstance { index: 1 } }).unwrap();
    assert_eq!(twin.ground_truth().unwrap(), after);
    assert_eq!(twin_out.settle.steps, out.settle.steps);

    // Emptying the tote refills it with the next seed's drop.
    cam.pick(&by_index).unwrap();
    let last = cam.pick(&by_index).unwrap();
    assert!(last.refilled && last.instances_after == 0);
    assert_eq!(cam.ground_truth().unwrap().len(), 3);
}

#[test]
fn an_empty_tote_without_refill_refuses_picks() {
    let mut cam = camera(1, SimToteMode::Persistent, false);
    cam.open().unwrap();
    let req = PickRequest { target: PickTarget::SimInstance { index: 0 } };
    let out = cam.pick(&req).unwrap();
    assert_eq!((out.instances_after, out.refilled), (0, false));
    assert_eq!(refusal(cam.pick(&req).unwrap_err()), PickRefusal::EmptyTote);
    assert!(cam.ground_truth().unwrap().is_empty());
}

#[test]
fn cameras_that_cannot_simulate_refuse_picks() {
    let req = PickRequest { target: PickTarget::SimInstance { index: 0 } };
    let mut fresh = camera(1, SimToteMode::FreshEachFrame, true);
    assert!(matches!(fresh.pick(&req), Err(CameraError::Unsupported(_))));
    let mut replay = ReplayCamera::new("/nonexistent", ReplayConfig::new("test"));
    assert!(matches!(act_out_pick(&mut replay, &req), Err(CameraError::Unsupported(_))));
}
