use std::fmt;
use std::str::FromStr;

/// Object category. The six NOCS categories are named; anything else is
/// [`Category::Other`], since the method is zero-shot over categories.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Category {
    /// NOCS class 1.
    Bottle,
    /// NOCS class 2.
    Bowl,
    /// NOCS class 3.
    Camera,
    /// NOCS class 4.
    Can,
    /// NOCS class 5.
    Laptop,
    /// NOCS class 6.
    Mug,
    /// Any other category, by name.
    Other(String),
}

impl Category {
    /// The category of a NOCS class id (1..=6); `None` otherwise.
    pub fn from_nocs_id(id: u32) -> Option<Self> {
        Some(match id {
            1 => Self::Bottle,
            2 => Self::Bowl,
            3 => Self::Camera,
            4 => Self::Can,
            5 => Self::Laptop,
            6 => Self::Mug,
            _ => return None,
        })
    }

    /// The NOCS class id, `None` for [`Category::Other`].
    pub fn nocs_id(&self) -> Option<u32> {
        Some(match self {
            Self::Bottle => 1,
            Self::Bowl => 2,
            Self::Camera => 3,
            Self::Can => 4,
            Self::Laptop => 5,
            Self::Mug => 6,
            Self::Other(_) => return None,
        })
    }

    /// Whether NOCS evaluation treats the category as symmetric about its
    /// `y` axis (bottle, bowl, can; and mug, as the paper does, when the
    /// handle is not visible).
    pub fn is_y_symmetric(&self) -> bool {
        matches!(self, Self::Bottle | Self::Bowl | Self::Can | Self::Mug)
    }

    /// Lower-case name.
    pub fn name(&self) -> &str {
        match self {
            Self::Bottle => "bottle",
            Self::Bowl => "bowl",
            Self::Camera => "camera",
            Self::Can => "can",
            Self::Laptop => "laptop",
            Self::Mug => "mug",
            Self::Other(s) => s,
        }
    }

    /// The six NOCS categories in class-id order.
    pub fn nocs() -> [Category; 6] {
        [
            Self::Bottle,
            Self::Bowl,
            Self::Camera,
            Self::Can,
            Self::Laptop,
            Self::Mug,
        ]
    }
}

impl fmt::Display for Category {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Category {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let lower = s.trim().to_ascii_lowercase();
        Ok(Self::nocs()
            .into_iter()
            .find(|c| c.name() == lower)
            .unwrap_or(Self::Other(lower)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_and_names_round_trip() {
        for c in Category::nocs() {
            assert_eq!(
                Category::from_nocs_id(c.nocs_id().unwrap()),
                Some(c.clone())
            );
            assert_eq!(c.name().parse::<Category>().unwrap(), c);
        }
        assert_eq!(
            "Teapot".parse::<Category>().unwrap(),
            Category::Other("teapot".into())
        );
        assert_eq!(Category::from_nocs_id(7), None);
        assert!(Category::Can.is_y_symmetric() && !Category::Laptop.is_y_symmetric());
    }
}
