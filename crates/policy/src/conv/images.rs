//! Observation images (`u8` RGB, `f32` depth, either layout) → one channels-last f32 tensor.

use candle_core::{CpuStorage, DType, Device, Tensor};
use rayon::prelude::*;

/// Images `(L, C, H, W)` (`true`) or `(L, H, W, C)` (`false`) → one `L, H, W, ΣC` f32 tensor,
/// channels in the order given; `u8` values are scaled by 1/255, other dtypes converted to f32.
/// One pass over the output, images in parallel.
pub(crate) fn images_nhwc(parts: &[(Tensor, bool)]) -> candle_core::Result<Tensor> {
    enum Src<'a> {
        U8(&'a [u8]),
        F32(&'a [f32]),
    }
    let Some((first, first_chw)) = parts.first() else {
        candle_core::bail!("images_nhwc: no image");
    };
    let d = first.dims4()?;
    let (l, h, w) = if *first_chw {
        (d.0, d.2, d.3)
    } else {
        (d.0, d.1, d.2)
    };
    let mut owned = Vec::with_capacity(parts.len());
    for (t, chw) in parts {
        let t = match t.dtype() {
            DType::U8 | DType::F32 => t.contiguous()?,
            _ => t.to_dtype(DType::F32)?.contiguous()?,
        };
        let (a, b, c, e) = t.dims4()?;
        let (tl, th, tw, tc) = if *chw { (a, c, e, b) } else { (a, b, c, e) };
        if (tl, th, tw) != (l, h, w) {
            candle_core::bail!("images_nhwc: image {:?} does not match {:?}", t.dims(), d);
        }
        owned.push((t, *chw, tc));
    }
    let guards: Vec<_> = owned
        .iter()
        .map(|(t, _, _)| t.storage_and_layout())
        .collect();
    let mut srcs = Vec::with_capacity(owned.len());
    for ((s, lay), (_, chw, c)) in guards.iter().zip(&owned) {
        let candle_core::Storage::Cpu(cpu) = &**s else {
            candle_core::bail!("images_nhwc: expected CPU tensors");
        };
        let (a, b) = lay
            .contiguous_offsets()
            .ok_or_else(|| candle_core::Error::Msg("images_nhwc: not contiguous".into()))?;
        let src = match cpu {
            CpuStorage::U8(v) => Src::U8(&v[a..b]),
            CpuStorage::F32(v) => Src::F32(&v[a..b]),
            _ => candle_core::bail!("images_nhwc: unexpected dtype"),
        };
        srcs.push((src, *chw, *c));
    }
    let ctot: usize = srcs.iter().map(|s| s.2).sum();
    let hw = h * w;
    let mut out = vec![0f32; l * hw * ctot];
    out.par_chunks_mut((hw * ctot).max(1))
        .enumerate()
        .for_each(|(img, dst)| {
            let mut off = 0;
            for (src, chw, c) in &srcs {
                let (c, base) = (*c, img * hw * *c);
                // (pixel, channel) → source index, per layout
                let at = |p: usize, ch: usize| {
                    if *chw {
                        base + ch * hw + p
                    } else {
                        base + p * c + ch
                    }
                };
                for p in 0..hw {
                    let row = &mut dst[p * ctot + off..p * ctot + off + c];
                    match src {
                        Src::U8(v) => {
                            for (ch, o) in row.iter_mut().enumerate() {
                                *o = f32::from(v[at(p, ch)]) * (1.0 / 255.0); // as candle's `/ 255.0` (an affine)
                            }
                        }
                        Src::F32(v) => {
                            for (ch, o) in row.iter_mut().enumerate() {
                                *o = v[at(p, ch)];
                            }
                        }
                    }
                }
                off += c;
            }
        });
    Tensor::from_vec(out, (l, h, w, ctot), &Device::Cpu)
}

/// [`images_nhwc`] as candle ops on `device` (the path of a non-CPU device; any device): each
/// image moves there as it is, then permute, convert and concatenate.
pub(crate) fn images_nhwc_composed(
    parts: &[(Tensor, bool)],
    device: &Device,
) -> candle_core::Result<Tensor> {
    let mut chans = Vec::with_capacity(parts.len());
    for (x, chw) in parts {
        let x = x.to_device(device)?;
        let x = if *chw { x.permute((0, 2, 3, 1))? } else { x };
        chans.push(match x.dtype() {
            DType::U8 => (x.to_dtype(DType::F32)? / 255.0)?,
            DType::F32 => x,
            _ => x.to_dtype(DType::F32)?,
        });
    }
    Tensor::cat(&chans, 3)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::max_abs_diff;

    /// The one-pass image conversion equals candle's permute + to_dtype + cat, bit for bit, and
    /// so does the composed fallback.
    #[test]
    fn images_nhwc_matches_permute_convert_and_cat() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        let (l, h, w) = (3, 5, 7);
        let rgb: Vec<u8> = (0..l * 3 * h * w).map(|i| (i * 37 % 256) as u8).collect();
        let rgb = Tensor::from_vec(rgb, (l, 3, h, w), &dev)?;
        let depth = Tensor::rand(0f32, 1.0, (l, h, w, 1), &dev)?;
        let depth_chw = Tensor::rand(0f32, 1.0, (l, 2, h, w), &dev)?;
        let want = Tensor::cat(
            &[
                (rgb.permute((0, 2, 3, 1))?.to_dtype(DType::F32)? / 255.0)?,
                depth.clone(),
                depth_chw.permute((0, 2, 3, 1))?,
            ],
            3,
        )?;
        let parts = [(rgb, true), (depth, false), (depth_chw, true)];
        let got = images_nhwc(&parts)?;
        assert_eq!(got.dims(), &[l, h, w, 6]);
        assert_eq!(max_abs_diff(&got, &want)?, 0.0);
        // the non-CPU path's composition, run here on the CPU, gives the same bits
        let composed = images_nhwc_composed(&parts, &dev)?;
        assert_eq!(max_abs_diff(&composed, &got)?, 0.0);
        Ok(())
    }
}
