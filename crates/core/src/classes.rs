//! Object classes: the evaluated BigBird products, clutter, and the background.

use serde::{Deserialize, Serialize};

/// The 11 BigBird products the GMU Kitchens paper evaluates, in the order third-party
/// detectors use as labels 1..=11. The first, the glass Coca-Cola bottle, is transparent.
pub const BIGBIRD_OBJECTS: [&str; 11] = [
    "coca_cola_glass_bottle",
    "coffee_mate_french_vanilla",
    "honey_bunches_of_oats_honey_roasted",
    "hunts_sauce",
    "mahatma_rice",
    "nature_valley_soft_baked_oatmeal_squares_cinnamon_brown_sugar",
    "nature_valley_sweet_and_salty_nut_almond",
    "palmolive_orange",
    "pop_secret_light_butter",
    "pringles_bbq",
    "red_bull",
];

/// Short names of the 11 products, as the paper's table columns (same order).
pub const BIGBIRD_SHORT_NAMES: [&str; 11] = [
    "coca cola",
    "coffee mate",
    "honey b.",
    "hunts",
    "mahatma",
    "nature v.1",
    "nature v.2",
    "palmolive",
    "pop secret",
    "pringles",
    "red bull",
];

/// Index of a class in a [`ClassSet`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct ClassId(pub u16);

/// One object class.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectClass {
    /// The dataset's name for it (`snake_case`).
    pub name: String,
    /// Whether recall and AP are reported for it (clutter classes are not evaluated).
    pub evaluated: bool,
    /// Whether the depth sensor fails on it (reported separately: "without transparent").
    pub transparent: bool,
}

/// The classes of a dataset, indexed by [`ClassId`].
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ClassSet {
    /// The classes, in id order.
    pub classes: Vec<ObjectClass>,
}

impl ClassSet {
    /// The 11 evaluated BigBird products (ids 0..=10), the glass bottle marked transparent.
    pub fn bigbird() -> Self {
        Self {
            classes: BIGBIRD_OBJECTS
                .iter()
                .map(|n| ObjectClass {
                    name: (*n).to_string(),
                    evaluated: true,
                    transparent: *n == "coca_cola_glass_bottle",
                })
                .collect(),
        }
    }

    /// Add a class and return its id (the existing id if the name is already present).
    pub fn add(&mut self, class: ObjectClass) -> ClassId {
        if let Some(id) = self.id_of(&class.name) {
            return id;
        }
        self.classes.push(class);
        ClassId((self.classes.len() - 1) as u16)
    }

    /// Look a class up by name.
    pub fn id_of(&self, name: &str) -> Option<ClassId> {
        self.classes.iter().position(|c| c.name == name).map(|i| ClassId(i as u16))
    }

    /// The class with this id.
    pub fn get(&self, id: ClassId) -> Option<&ObjectClass> {
        self.classes.get(id.0 as usize)
    }

    /// The class's name, or `class_<id>` for an id outside the set.
    pub fn name(&self, id: ClassId) -> String {
        self.get(id).map_or_else(|| format!("class_{}", id.0), |c| c.name.clone())
    }

    /// A short name for labels: the paper's column name for a BigBird product, else the name.
    pub fn short_name(&self, id: ClassId) -> String {
        let name = self.name(id);
        BIGBIRD_OBJECTS.iter().position(|n| *n == name).map_or(name, |k| BIGBIRD_SHORT_NAMES[k].to_string())
    }

    /// Ids of the evaluated classes, in id order.
    pub fn evaluated(&self) -> impl Iterator<Item = ClassId> + '_ {
        self.classes.iter().enumerate().filter(|(_, c)| c.evaluated).map(|(i, _)| ClassId(i as u16))
    }

    /// Number of classes.
    pub fn len(&self) -> usize {
        self.classes.len()
    }

    /// Whether there are no classes.
    pub fn is_empty(&self) -> bool {
        self.classes.is_empty()
    }
}
