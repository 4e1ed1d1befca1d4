//! The swept mask's moments and bounding box.

use crate::detect::Window;
use crate::moments::Moments;

/// Moments and bounding box of the swept mask (pixels whose max − min exceeds a threshold),
/// computed without storing the pixels.
pub(super) struct MaskMoments {
    pub(super) moments: Moments,
    pub(super) bbox: [usize; 4],
}

impl MaskMoments {
    pub(super) fn of(min: &[u8], max: &[u8], threshold: u8, width: usize) -> Self {
        let mut m = Self {
            moments: Moments::default(),
            bbox: [usize::MAX, usize::MAX, 0, 0],
        };
        for (i, (&lo, &hi)) in min.iter().zip(max).enumerate() {
            if hi - lo > threshold {
                let (x, y) = (i % width, i / width);
                m.moments.add(x as f64, y as f64);
                m.bbox = [
                    m.bbox[0].min(x),
                    m.bbox[1].min(y),
                    m.bbox[2].max(x),
                    m.bbox[3].max(y),
                ];
            }
        }
        m
    }

    pub(super) fn bounding(&self, width: u32, height: u32) -> Window {
        Window {
            x0: self.bbox[0].min(width as usize) as u32,
            y0: self.bbox[1].min(height as usize) as u32,
            x1: (self.bbox[2] + 1).min(width as usize) as u32,
            y1: (self.bbox[3] + 1).min(height as usize) as u32,
        }
    }

    pub(super) fn principal_axis(&self) -> [f64; 2] {
        self.moments.major_axis()
    }
}
