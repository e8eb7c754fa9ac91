//! [`LightTable`]: one unit direction and one RGB intensity per light, in light (LED) order:
//! what a light calibration says, what the simulator knows exactly, and what a capture's
//! stack takes its lights from. The workspace's one light-table type.

/// Directions toward the lights and their relative RGB intensities, by light number.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LightTable {
    /// Unit direction from the object toward each light.
    pub directions: Vec<[f32; 3]>,
    /// Relative RGB intensity of each light.
    pub intensities: Vec<[f32; 3]>,
}

impl LightTable {
    /// `directions` with equal (unit) intensities.
    pub fn equal(directions: Vec<[f32; 3]>) -> LightTable {
        let intensities = vec![[1.0; 3]; directions.len()];
        LightTable {
            directions,
            intensities,
        }
    }

    /// Lights it has a direction and an intensity for.
    pub fn len(&self) -> usize {
        self.directions.len().min(self.intensities.len())
    }

    /// Whether it has none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The lights `indices` picks, in that order.
    ///
    /// # Panics
    /// If an index is not below [`LightTable::len`].
    pub fn select(&self, indices: impl IntoIterator<Item = usize>) -> LightTable {
        let (directions, intensities) = indices
            .into_iter()
            .map(|i| (self.directions[i], self.intensities[i]))
            .unzip();
        LightTable {
            directions,
            intensities,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_selection_keeps_each_lights_pair_in_the_order_asked() {
        let t = LightTable {
            directions: vec![[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.6, 0.8]],
            intensities: vec![[1.0; 3], [2.0; 3], [3.0; 3]],
        };
        let s = t.select([2, 0]);
        assert_eq!(s.directions, [[0.0, 0.6, 0.8], [0.0, 0.0, 1.0]]);
        assert_eq!(s.intensities, [[3.0; 3], [1.0; 3]]);
        assert_eq!(
            LightTable::equal(vec![[0.0, 0.0, 1.0]]).intensities,
            [[1.0; 3]]
        );
        assert!(LightTable::default().is_empty());
    }
}
