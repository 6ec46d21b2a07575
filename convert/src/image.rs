//! Camera images between formats: JPEG or PNG bytes from episode files and LeRobot datasets
//! decoded to packed 8-bit RGB, brought to the square training size, and encoded as the 8-bit RGB
//! PNG files LeRobot's `image` features hold.

use fowm_camera::crop::SquareCrop;
use fowm_camera::frame::MAX_SIDE;

/// A decoded image: packed RGB, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rgb {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `width * height * 3` bytes, row after row.
    pub data: Vec<u8>,
}

/// Decodes a JPEG or PNG (told apart by their magic bytes) to RGB; greyscale is expanded and an
/// alpha channel dropped.
pub fn decode(bytes: &[u8]) -> Result<Rgb, String> {
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        decode_png(bytes)
    } else if bytes.starts_with(&[0xFF, 0xD8]) {
        decode_jpeg(bytes)
    } else {
        Err("neither JPEG nor PNG data".into())
    }
}

fn decode_jpeg(bytes: &[u8]) -> Result<Rgb, String> {
    use zune_jpeg::zune_core::bytestream::ZCursor;
    use zune_jpeg::zune_core::colorspace::ColorSpace;
    use zune_jpeg::zune_core::options::DecoderOptions;
    let opts = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::RGB)
        .set_max_width(MAX_SIDE)
        .set_max_height(MAX_SIDE);
    let mut d = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(bytes), opts);
    let data = d.decode().map_err(|e| format!("JPEG: {e:?}"))?;
    let info = d.info().ok_or("JPEG without a header")?;
    let (w, h) = (info.width as usize, info.height as usize);
    if data.len() != w * h * 3 {
        return Err(format!(
            "JPEG decoded to {} bytes, not {w}x{h} RGB",
            data.len()
        ));
    }
    Ok(Rgb {
        width: w,
        height: h,
        data,
    })
}

fn decode_png(bytes: &[u8]) -> Result<Rgb, String> {
    let mut d = png::Decoder::new(std::io::Cursor::new(bytes));
    d.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut r = d.read_info().map_err(|e| format!("PNG: {e}"))?;
    let (w, h) = (r.info().width as usize, r.info().height as usize);
    if w > MAX_SIDE || h > MAX_SIDE {
        return Err(format!("PNG is {w}x{h}, larger than {MAX_SIDE} a side"));
    }
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).map_err(|e| format!("PNG: {e}"))?;
    buf.truncate(info.buffer_size());
    let (w, h) = (info.width as usize, info.height as usize);
    let data = match info.color_type {
        png::ColorType::Rgb => buf,
        png::ColorType::Rgba => buf
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        png::ColorType::Grayscale => buf.iter().flat_map(|&v| [v, v, v]).collect(),
        png::ColorType::GrayscaleAlpha => buf
            .chunks_exact(2)
            .flat_map(|p| [p[0], p[0], p[0]])
            .collect(),
        png::ColorType::Indexed => return Err("PNG palette was not expanded".into()),
    };
    Ok(Rgb {
        width: w,
        height: h,
        data,
    })
}

/// `img` as a `size` × `size` square: centre-cropped and area-resized when larger, unchanged when
/// it already is that size. Enlarging is refused (it would invent detail the camera never saw).
pub fn to_square(img: Rgb, size: usize) -> Result<Vec<u8>, String> {
    if img.width == size && img.height == size {
        return Ok(img.data);
    }
    if img.width.min(img.height) < size {
        return Err(format!(
            "the image is {}x{}, smaller than the {size}x{size} asked for",
            img.width, img.height
        ));
    }
    let crop = SquareCrop::new(img.width, img.height, size);
    Ok(crop.resize_rgb(&img.data, img.width * 3))
}

/// Encodes packed RGB as an 8-bit RGB PNG. `fast` trades file size for speed (LeRobot itself
/// uses zlib level 6; any level decodes to the same pixels).
pub fn encode_png(data: &[u8], width: usize, height: usize, fast: bool) -> Vec<u8> {
    let mut out = Vec::with_capacity(data.len() / 2);
    {
        let mut e = png::Encoder::new(&mut out, width as u32, height as u32);
        e.set_color(png::ColorType::Rgb);
        e.set_depth(png::BitDepth::Eight);
        if fast {
            e.set_compression(png::Compression::Fast);
            e.set_filter(png::FilterType::Up);
        }
        let mut w = e.write_header().expect("PNG header into memory");
        w.write_image_data(data).expect("PNG data into memory");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trips_exactly_and_jpeg_decodes() {
        let (w, h) = (5, 3);
        let data: Vec<u8> = (0..w * h * 3).map(|i| (i * 17 % 256) as u8).collect();
        for fast in [true, false] {
            let png = encode_png(&data, w, h, fast);
            let back = decode(&png).unwrap();
            assert_eq!((back.width, back.height), (w, h));
            assert_eq!(back.data, data);
        }
        let mut jpeg = Vec::new();
        let flat = vec![200u8; 16 * 8 * 3];
        jpeg_encoder::Encoder::new(&mut jpeg, 95)
            .encode(&flat, 16, 8, jpeg_encoder::ColorType::Rgb)
            .unwrap();
        let back = decode(&jpeg).unwrap();
        assert_eq!(
            (back.width, back.height, back.data.len()),
            (16, 8, 16 * 8 * 3)
        );
        assert!(back.data.iter().all(|&v| v.abs_diff(200) <= 2));
        assert!(decode(b"GIF89a").unwrap_err().contains("neither"));
    }

    #[test]
    fn squares_shrink_but_never_grow() {
        let img = Rgb {
            width: 4,
            height: 2,
            data: vec![10; 4 * 2 * 3],
        };
        assert_eq!(to_square(img.clone(), 2).unwrap(), vec![10; 12]);
        assert!(to_square(img, 3).unwrap_err().contains("smaller"));
    }
}
