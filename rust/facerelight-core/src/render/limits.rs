//! Checks of sizes against the device's limits, so that what it cannot
//! hold is a one-line error naming the argument, not wgpu's panic text.

use crate::error::InputError;
use crate::gpu::GpuContext;

use super::options::TargetFormat;
use super::readback;

/// Refuses, naming `arg`, a `width` x `height` texture of this GPU: zero
/// or over its largest texture side.
pub(crate) fn check_size(
    ctx: &GpuContext,
    arg: &str,
    width: u32,
    height: u32,
) -> Result<(), InputError> {
    let max = ctx.device.limits().max_texture_dimension_2d;
    if width == 0 || height == 0 || width > max || height > max {
        return Err(InputError::new(
            arg,
            format!(
                "expected 1..={max} pixels on each side (this GPU's \
                 max_texture_dimension_2d), got {width}x{height}"
            ),
        ));
    }
    Ok(())
}

/// Mebibytes, for messages.
fn mib(bytes: u64) -> String {
    format!("{:.0} MiB", bytes as f64 / f64::from(1u32 << 20))
}

/// `check_size`, and the readback buffer of a `width` x `height` image of
/// `bytes_per_pixel` (`what`) within the device's largest buffer.
pub(crate) fn check_image_size(
    ctx: &GpuContext,
    arg: &str,
    width: u32,
    height: u32,
    bytes_per_pixel: u32,
    what: &str,
) -> Result<(), InputError> {
    check_size(ctx, arg, width, height)?;
    let max = ctx.device.limits().max_buffer_size;
    let bytes_for =
        |w: u32, h: u32| u64::from(readback::padded_row_bytes(w, bytes_per_pixel)) * u64::from(h);
    let bytes = bytes_for(width, height);
    if bytes > max {
        // The largest square image whose buffer fits, for the message.
        let mut side = ((max / u64::from(bytes_per_pixel)) as f64).sqrt() as u32;
        while side > 0 && bytes_for(side, side) > max {
            side -= 1;
        }
        return Err(InputError::new(
            arg,
            format!(
                "{width}x{height} is too large for this GPU: {what} ({bytes_per_pixel} bytes a \
                 pixel) would take {}, over the device's limit of {} per buffer \
                 (max_buffer_size = {max} bytes); at most {side}x{side}, or as many pixels in \
                 another shape",
                mib(bytes),
                mib(max),
            ),
        ));
    }
    Ok(())
}

/// Refuses, naming `arg`, a `width` x `height` frame on `format` that the
/// device cannot hold: a side over its largest texture, or a readback
/// buffer over its largest buffer. [`super::Renderer::new`] checks this first.
pub fn check_frame_size(
    ctx: &GpuContext,
    arg: &str,
    width: u32,
    height: u32,
    format: TargetFormat,
) -> Result<(), InputError> {
    let what = format!("an {} frame's readback buffer", format.name());
    check_image_size(ctx, arg, width, height, format.bytes_per_pixel(), &what)
}

/// Checks that `bytes` of `what` fit in one buffer of the device.
pub(crate) fn check_buffer(
    ctx: &GpuContext,
    arg: &str,
    what: &str,
    bytes: u64,
) -> Result<(), InputError> {
    let max = ctx.device.limits().max_buffer_size;
    if bytes > max {
        return Err(InputError::new(
            arg,
            format!(
                "too large for this GPU: {what} would take {}, over the device's limit of {} \
                 per buffer (max_buffer_size = {max} bytes)",
                mib(bytes),
                mib(max),
            ),
        ));
    }
    Ok(())
}
