use std::collections::BTreeMap;
use std::path::Path;

use image::DynamicImage;

use super::image_io::decode;
use crate::{Category, CoreError, Image, Mask, Result};

/// One line of a NOCS `*_meta.txt`: `instance_id class_id model_name`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NocsInstance {
    /// Instance id as written in the mask image.
    pub instance_id: u8,
    /// NOCS class id (0 = distractor, 1..=6 the NOCS categories).
    pub class_id: u32,
    /// Category of `class_id`, `None` for distractors.
    pub category: Option<Category>,
    /// Model name (REAL275) or `synset id` (CAMERA25: the synset and id are
    /// joined with a `/`).
    pub model: String,
}

/// Parses a NOCS meta file. REAL lines have three fields
/// (`id class model`), CAMERA lines four (`id class synset model_id`).
///
/// # Errors
/// [`CoreError::Io`] for unreadable files, [`CoreError::Parse`] naming the
/// line for malformed ones.
pub fn load_nocs_meta(path: impl AsRef<Path>) -> Result<Vec<NocsInstance>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| CoreError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        let bad = |reason: String| CoreError::Parse {
            path: path.to_path_buf(),
            line: i + 1,
            reason,
        };
        let (id, class, model) = match fields.as_slice() {
            [id, class, model] => (*id, *class, (*model).to_string()),
            [id, class, synset, model] => (*id, *class, format!("{synset}/{model}")),
            _ => {
                return Err(bad(format!(
                    "expected `instance_id class_id model_name`, got {} fields",
                    fields.len()
                )));
            }
        };
        let instance_id = id
            .parse::<u8>()
            .map_err(|_| bad(format!("instance id `{id}` is not an integer in 0..=254")))?;
        let class_id = class
            .parse::<u32>()
            .map_err(|_| bad(format!("class id `{class}` is not an integer")))?;
        out.push(NocsInstance {
            instance_id,
            class_id,
            category: Category::from_nocs_id(class_id),
            model,
        });
    }
    Ok(out)
}

/// Loads a NOCS instance-id mask: an 8-bit image of instance ids, 255 for
/// background. Single-channel images are read directly; RGB(A) images (the
/// CAMERA25 files) use the red channel, as the NOCS loader does.
///
/// # Errors
/// [`CoreError::Io`]/[`CoreError::ImageDecode`] for unreadable files,
/// [`CoreError::ImageFormat`] for 16-bit or float images.
pub fn load_instance_ids(path: impl AsRef<Path>) -> Result<Image<u8>> {
    let path = path.as_ref();
    let img = decode(path)?;
    let (w, h) = (img.width(), img.height());
    let data: Vec<u8> = match &img {
        DynamicImage::ImageLuma8(g) => g.as_raw().clone(),
        DynamicImage::ImageRgb8(_) | DynamicImage::ImageRgba8(_) => {
            img.to_rgb8().pixels().map(|p| p.0[0]).collect()
        }
        other => {
            return Err(CoreError::ImageFormat {
                path: path.to_path_buf(),
                found: format!("{:?}", other.color()),
                expected: "an instance mask must be an 8-bit image of ids (255 = background)"
                    .into(),
            });
        }
    };
    Image::from_vec(w, h, data)
}

/// Splits an instance-id image into one [`Mask`] per id (background 255
/// excluded), ordered by id.
pub fn instance_masks(ids: &Image<u8>) -> BTreeMap<u8, Mask> {
    let mut present = [false; 256];
    for &id in ids.as_slice() {
        present[usize::from(id)] = true;
    }
    (0u8..255)
        .filter(|&id| present[usize::from(id)])
        .map(|id| (id, ids.map(|&p| p == id)))
        .collect()
}

impl Image<u8> {
    /// The mask of one instance id.
    ///
    /// # Errors
    /// [`CoreError::MissingInstance`] when the id does not occur (the message
    /// lists the ids that do); `path` only labels the message.
    pub fn instance_mask(&self, id: u8, path: &Path) -> Result<Mask> {
        let m = self.map(|&p| p == id);
        if m.count() == 0 {
            return Err(CoreError::MissingInstance {
                path: path.to_path_buf(),
                id,
                present: instance_masks(self).into_keys().collect(),
            });
        }
        Ok(m)
    }

    /// The object mask of an id image: instance `id`, or without one the
    /// single value other than the background values 0 and 255 (a binary
    /// 0/1 mask, or an id mask holding one object).
    ///
    /// # Errors
    /// [`CoreError::MissingInstance`] for an `id` that does not occur;
    /// [`CoreError::AmbiguousMask`] without an `id` when there is no
    /// foreground or several ids (it lists them). `path` only labels the
    /// message.
    pub fn object_mask(&self, id: Option<u8>, path: &Path) -> Result<Mask> {
        if let Some(id) = id {
            return self.instance_mask(id, path);
        }
        let mut present = [false; 256];
        for &v in self.as_slice() {
            present[usize::from(v)] = true;
        }
        let ids: Vec<u8> = (1u8..255).filter(|&v| present[usize::from(v)]).collect();
        match ids[..] {
            [only] => self.instance_mask(only, path),
            _ => Err(CoreError::AmbiguousMask {
                path: path.to_path_buf(),
                present: ids,
            }),
        }
    }
}
