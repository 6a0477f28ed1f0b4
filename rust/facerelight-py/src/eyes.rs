//! `Eyes`: one face's eye highlights, passed to each frame that draws them.

use std::sync::atomic::{AtomicU64, Ordering};

use pyo3::prelude::*;

static NEXT_EYES_ID: AtomicU64 = AtomicU64::new(1);

/// The eye highlights of one face (section 5): hemisphere centres (world),
/// the face's forward direction and the cornea's radius.
#[pyclass(module = "facerelight._core", frozen)]
pub struct Eyes {
    /// Tells handles apart: a frame with other eyes than the last one drawn
    /// places its own (see `Renderer::place_eyes`).
    pub id: u64,
    pub centres: Vec<[f32; 3]>,
    pub forward: [f32; 3],
    pub radius: f32,
}

impl Eyes {
    pub fn new(centres: Vec<[f32; 3]>, forward: [f32; 3], radius: f32) -> Self {
        Eyes {
            id: NEXT_EYES_ID.fetch_add(1, Ordering::Relaxed),
            centres,
            forward,
            radius,
        }
    }
}

#[pymethods]
impl Eyes {
    /// How many eyes (hemispheres) the handle holds.
    #[getter]
    fn count(&self) -> usize {
        self.centres.len()
    }

    #[getter]
    fn radius(&self) -> f32 {
        self.radius
    }
}
