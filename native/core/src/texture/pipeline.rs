//! The steps shared by training and inference: per-vertex albedo → dilated low-resolution UV
//! texture → bilinear A_up, and images ↔ tensors (N×3×H×W, top row first like the images).

use super::{dilate, rasterize, UvLayout};
use crate::io::image::Rgb32Image;
use crate::{Error, Result};
use tch::{Device, Kind, Tensor};

/// The low-resolution texture the super-resolution starts from: `albedo` (V×3 linear, flat)
/// rasterised at `size`² and dilated over the whole image, so neither the network nor bilinear
/// upsampling ever sees the black background.
pub fn low_res_albedo(layout: &UvLayout, albedo: &[f32], size: usize) -> Result<Rgb32Image> {
    let mut r = rasterize(layout, albedo, size, size)?;
    if !r.coverage.iter().any(|&c| c) {
        return Err(Error::invalid("UV layout", format!("{} triangles", layout.triangles.len()), format!("covers no texel centre at {size}×{size}")));
    }
    dilate(&mut r.image, &r.coverage, usize::MAX);
    Ok(r.image)
}

/// `image` as a 1×3×H×W float tensor on `device`.
pub fn image_to_tensor(image: &Rgb32Image, device: Device) -> Tensor {
    Tensor::from_slice(&image.data).view([1, image.height as i64, image.width as i64, 3]).permute([0, 3, 1, 2]).contiguous().to_device(device)
}

/// Image `index` of an N×3×H×W tensor.
pub fn tensor_to_image(t: &Tensor, index: i64) -> Result<Rgb32Image> {
    let size = t.size();
    if size.len() != 4 || size[1] != 3 {
        return Err(Error::invalid("image tensor", format!("shape {size:?}"), "expected N×3×H×W"));
    }
    let hwc = t.f_get(index)?.f_permute([1, 2, 0])?.f_to_device(Device::Cpu)?.f_to_kind(Kind::Float)?.f_contiguous()?;
    Rgb32Image::from_data(size[3] as usize, size[2] as usize, Vec::<f32>::try_from(hwc.f_view([-1])?)?)
}

/// Bilinear upsampling (half-texel-centre convention, as texture samplers do) of N×3×h×w to `size`².
pub fn bilinear_upsample_tensor(t: &Tensor, size: usize) -> Tensor {
    t.upsample_bilinear2d([size as i64, size as i64], false, None, None)
}

/// `image` bilinearly resampled to `size`², on the CPU.
pub fn bilinear_upsample(image: &Rgb32Image, size: usize) -> Result<Rgb32Image> {
    tensor_to_image(&bilinear_upsample_tensor(&image_to_tensor(image, Device::Cpu), size), 0)
}

/// Box-filtered `image` down to `size`² (sides must divide evenly); for making low-resolution
/// inputs from textures in tests and reports.
pub fn box_downsample(image: &Rgb32Image, size: usize) -> Result<Rgb32Image> {
    if size == 0 || image.width % size != 0 || image.height % size != 0 {
        return Err(Error::invalid("downsample size", size, format!("must divide {}×{}", image.width, image.height)));
    }
    let k = (image.width / size) as i64;
    let t = image_to_tensor(image, Device::Cpu).avg_pool2d([k, k], [k, k], [0, 0], false, true, None::<i64>);
    tensor_to_image(&t, 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::texture::uv_raster::tests::grid_layout;

    #[test]
    fn tensors_keep_the_storage_order() {
        let mut img = Rgb32Image::new(3, 2);
        img.set_pixel(2, 0, [0.1, 0.2, 0.3]);
        let t = image_to_tensor(&img, Device::Cpu);
        assert_eq!(t.size(), vec![1, 3, 2, 3]);
        assert!((t.double_value(&[0, 1, 0, 2]) - 0.2).abs() < 1e-7);
        assert_eq!(tensor_to_image(&t, 0).unwrap(), img);
    }

    #[test]
    fn low_res_albedo_fills_and_upsamples_constant_fields_exactly() {
        let layout = grid_layout(4, 0.2, 0.7);
        let albedo = vec![0.25f32; layout.uvs.len() * 3];
        let low = low_res_albedo(&layout, &albedo, 16).unwrap();
        assert!(low.data.iter().all(|&v| (v - 0.25).abs() < 1e-6));
        let up = bilinear_upsample(&low, 64).unwrap();
        assert_eq!((up.width, up.height), (64, 64));
        assert!(up.data.iter().all(|&v| (v - 0.25).abs() < 1e-6));
        assert_eq!(box_downsample(&up, 8).unwrap().width, 8);
    }
}
