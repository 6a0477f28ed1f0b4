//! Copying a texture back to the CPU, with a deadline.

use std::sync::mpsc;

use crate::error::GpuError;
use crate::gpu::GpuContext;

/// Bytes per row of a copy, padded as wgpu requires.
pub fn padded_row_bytes(width: u32, bytes_per_pixel: u32) -> u32 {
    let unpadded = width * bytes_per_pixel;
    let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    unpadded.div_ceil(align) * align
}

/// A staging buffer sized for one texture of a given size and format.
pub struct Staging {
    pub buffer: wgpu::Buffer,
    pub width: u32,
    pub height: u32,
    pub bytes_per_pixel: u32,
    pub padded_row: u32,
}

impl Staging {
    pub fn new(device: &wgpu::Device, width: u32, height: u32, bytes_per_pixel: u32) -> Self {
        let padded_row = padded_row_bytes(width, bytes_per_pixel);
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("Staging::buffer"),
            size: u64::from(padded_row) * u64::from(height),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Staging {
            buffer,
            width,
            height,
            bytes_per_pixel,
            padded_row,
        }
    }

    /// Records the copy of `texture` into this buffer.
    pub fn record_copy(&self, encoder: &mut wgpu::CommandEncoder, texture: &wgpu::Texture) {
        encoder.copy_texture_to_buffer(
            texture.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &self.buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.padded_row),
                    rows_per_image: Some(self.height),
                },
            },
            wgpu::Extent3d {
                width: self.width,
                height: self.height,
                depth_or_array_layers: 1,
            },
        );
    }

    /// Maps the buffer once `submission` (the one holding the copy) is
    /// done and returns the rows without padding. Times out instead of
    /// hanging.
    pub fn read(
        &self,
        ctx: &GpuContext,
        submission: wgpu::SubmissionIndex,
    ) -> Result<Vec<u8>, GpuError> {
        let row = (self.width * self.bytes_per_pixel) as usize;
        let mut out = Vec::with_capacity(row * self.height as usize);
        self.read_rows(ctx, submission, |bytes| out.extend_from_slice(bytes))?;
        Ok(out)
    }

    /// Maps the buffer once `submission` is done and hands each row,
    /// without padding, to `row`: the caller converts straight from the
    /// mapped memory. Later submissions may still run meanwhile. Times out
    /// instead of hanging.
    pub fn read_rows(
        &self,
        ctx: &GpuContext,
        submission: wgpu::SubmissionIndex,
        mut row: impl FnMut(&[u8]),
    ) -> Result<(), GpuError> {
        let slice = self.buffer.slice(..);
        let (tx, rx) = mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            // The receiver is gone only if read() already returned an error.
            let _ = tx.send(r);
        });
        ctx.wait_for("readback", Some(submission))?;
        match rx.try_recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(GpuError::DeviceLost(format!("readback map failed: {e}"))),
            Err(_) => {
                return Err(GpuError::Timeout {
                    what: "readback map",
                    seconds: crate::gpu::GPU_TIMEOUT.as_secs_f64(),
                })
            }
        }
        let len = (self.width * self.bytes_per_pixel) as usize;
        {
            let data = slice
                .get_mapped_range()
                .map_err(|e| GpuError::DeviceLost(format!("readback map failed: {e}")))?;
            for chunk in data
                .chunks(self.padded_row as usize)
                .take(self.height as usize)
            {
                row(&chunk[..len]);
            }
        }
        self.buffer.unmap();
        Ok(())
    }
}
