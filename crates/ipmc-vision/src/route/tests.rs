use super::regions::cover;
use super::*;
use crate::Error;
use image::GrayImage;

#[test]
fn config_is_checked() {
    assert!(matches!(
        RouteOptions::builder().region_px(Some(4.0)).build(),
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "region_px",
            ..
        }))
    ));
    assert!(RouteOptions::builder().overlap(1.0).build().is_err());
    assert!(
        RouteOptions::builder()
            .outward(Some([0.0, 0.0]))
            .build()
            .is_err()
    );
}

#[test]
fn too_few_or_static_frames_are_typed_errors() {
    let frame = GrayImage::from_pixel(64, 64, image::Luma([100]));
    let mut learner = RouteLearner::new(RouteOptions::default()).expect("config");
    for _ in 0..5 {
        learner.push(&frame).expect("push");
    }
    assert!(matches!(
        learner.clone().finish(&mut vec![frame.clone(); 5]),
        Err(Error::RouteLearning { .. })
    ));
    for _ in 0..10 {
        learner.push(&frame).expect("push");
    }
    let err = learner
        .finish(&mut vec![frame.clone(); 15])
        .expect_err("static");
    assert!(err.to_string().contains("did not move"), "{err}");
    let mut learner = RouteLearner::new(RouteOptions::default()).expect("config");
    assert!(matches!(
        learner.push(&GrayImage::new(8, 8)),
        Err(Error::ImageTooSmall { .. })
    ));
    learner.push(&frame).expect("push");
    assert!(matches!(
        learner.push(&GrayImage::new(65, 64)),
        Err(Error::FrameSize { .. })
    ));
}

#[test]
fn regions_cover_the_path_with_overlap() {
    let path: Vec<[f64; 2]> = (0..=50).map(|i| [200.0 + 2.0 * i as f64, 300.0]).collect();
    let regions = cover(&path, 24.0, 48.0);
    // 100 px of path: 6 regions 24 px apart centred on it, the ends covered.
    assert_eq!(regions.len(), 6);
    assert!(regions[0].centre_px[0] <= 200.0 && regions[5].centre_px[0] >= 300.0);
    for pair in regions.windows(2) {
        approx::assert_abs_diff_eq!(
            pair[1].centre_px[0] - pair[0].centre_px[0],
            24.0,
            epsilon = 1e-9
        );
    }
}
