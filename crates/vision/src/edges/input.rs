//! Image input: what the detector accepts and how other images are converted.

use std::borrow::Cow;

use image::{DynamicImage, GrayImage};

use crate::{Result, VisionError};

/// The 8-bit grey image the detector works on.
///
/// * 8-bit grey is borrowed as it is;
/// * 16-bit grey is scaled to 8 bits (`v / 257`, rounded, as `image` does);
/// * colour (RGB/RGBA, 8/16-bit or float) is converted to luma with the Rec. 709 weights
///   of [`DynamicImage::to_luma8`]; grey + alpha drops the alpha.
///
/// # Errors
/// [`VisionError::UnsupportedImage`] for a colour type this version of `image` adds and
/// the detector does not know.
pub fn to_gray(image: &DynamicImage) -> Result<Cow<'_, GrayImage>> {
    match image {
        DynamicImage::ImageLuma8(g) => Ok(Cow::Borrowed(g)),
        DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA8(_)
        | DynamicImage::ImageLumaA16(_)
        | DynamicImage::ImageRgb8(_)
        | DynamicImage::ImageRgba8(_)
        | DynamicImage::ImageRgb16(_)
        | DynamicImage::ImageRgba16(_)
        | DynamicImage::ImageRgb32F(_)
        | DynamicImage::ImageRgba32F(_) => Ok(Cow::Owned(image.to_luma8())),
        other => Err(VisionError::UnsupportedImage {
            color: format!("{:?}", other.color()),
        }),
    }
}
