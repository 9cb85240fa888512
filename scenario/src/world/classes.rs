//! Resource states that nothing in a patient's model tells apart: the
//! exact solver merges them (`optimum`), and the calibration pools its
//! counts over them (`calibrate`), so that calibrated beliefs keep them
//! alike.

use agent::model::{Shape, Space};
use agent::ResourceState;

/// One patient's resource states (indices into its [`Space`]) grouped into
/// classes of states that no part of the model tells apart: the same
/// category (so the same health rows and expected rewards), the same
/// eligible positions (so the same eligible resources and obtention case),
/// the same discharge test, the same copy held through the step, and the
/// same successor with no grant and with each eligible grant. Two joint
/// states whose resource states are class by class alike therefore have the
/// same value, for the optimum and (when their bids are alike too) for a
/// mechanism.
#[derive(Clone, Debug)]
pub(crate) struct Classes {
    /// Per resource state index: its class.
    pub(crate) of: Vec<usize>,
    /// Per class: its member of lowest index, which stands for it.
    pub(crate) representative: Vec<usize>,
}

/// Per resource state index of the paper's pathway (docs/model.md §2.2)
/// of length `k`: its class
/// (states the model cannot tell apart, [`Classes`]). The calibration pools
/// its counts over a class, so that calibrated beliefs keep the classes
/// alike and the exact evaluation keeps its speed.
pub(crate) fn resource_classes(k: u32) -> Vec<usize> {
    let shape = Shape::chain(k);
    Classes::of_model(&Space::of(shape), shape).of
}

impl Classes {
    /// The classes of the model's own structure.
    pub(crate) fn of_model(space: &Space, shape: Shape) -> Classes {
        let k = shape.k;
        let index = |s: ResourceState| space.index(s).expect("a successor is reachable");
        let features = |s: ResourceState| {
            let eligible = s.eligible(shape);
            let grants: Vec<usize> = agent::model::positions(eligible)
                .map(|j| index(s.advance_in(shape, Some(j))))
                .collect();
            (
                s.category(k),
                eligible,
                s.complete(k),
                s.have.filter(|h| h.left > 0).map(|h| h.position),
                index(s.advance_in(shape, None)),
                grants,
            )
        };
        let mut keys = Vec::new();
        let mut classes = Classes {
            of: Vec::with_capacity(space.len()),
            representative: Vec::new(),
        };
        for (i, &s) in space.states().iter().enumerate() {
            let key = features(s);
            let class = match keys.iter().position(|known| *known == key) {
                Some(class) => class,
                None => {
                    keys.push(key);
                    classes.representative.push(i);
                    keys.len() - 1
                }
            };
            classes.of.push(class);
        }
        classes
    }

    /// Every resource state a class of its own.
    pub(crate) fn identity(states: usize) -> Classes {
        Classes {
            of: (0..states).collect(),
            representative: (0..states).collect(),
        }
    }

    pub(crate) fn count(&self) -> usize {
        self.representative.len()
    }
}
