//! The humanoid name tables: which bone names of the rigs engines import (and of the data sets
//! the models are trained on) mean the same body part, and the name normalisation matching uses.

/// The humanoid slots the name families know, in this order.
pub(super) const SLOTS: usize = 19;
/// Slots whose joint anchors the spine chain (the chain is its ancestors below the hips), by
/// preference: neck, head, left and right clavicle, left and right upper arm.
pub(super) const SPINE_ANCHORS: [usize; 6] = [1, 2, 3, 7, 4, 8];

/// A family of bone names for the humanoid slots: hips, neck, head, then left clavicle,
/// upper arm, lower arm, hand, the same on the right, then left upper leg, lower leg, foot,
/// toes, the same on the right.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NameFamily {
    /// Unity's `HumanBodyBones` names (also Godot's `SkeletonProfileHumanoid`).
    UnityHumanoid,
    /// Mixamo (`mixamorig:` prefix optional).
    Mixamo,
    /// Unreal Engine Mannequin (UE4 and UE5).
    UeMannequin,
    /// 100STYLE / Xsens BVH.
    Xsens,
    /// Bandai Namco Research Motion Dataset BVH.
    BandaiNamco,
}

impl NameFamily {
    pub const ALL: [NameFamily; 5] = [
        NameFamily::UnityHumanoid,
        NameFamily::Mixamo,
        NameFamily::UeMannequin,
        NameFamily::Xsens,
        NameFamily::BandaiNamco,
    ];

    /// The family's name for each slot.
    pub fn slot_names(self) -> [&'static str; SLOTS] {
        match self {
            NameFamily::UnityHumanoid => [
                "Hips",
                "Neck",
                "Head",
                "LeftShoulder",
                "LeftUpperArm",
                "LeftLowerArm",
                "LeftHand",
                "RightShoulder",
                "RightUpperArm",
                "RightLowerArm",
                "RightHand",
                "LeftUpperLeg",
                "LeftLowerLeg",
                "LeftFoot",
                "LeftToes",
                "RightUpperLeg",
                "RightLowerLeg",
                "RightFoot",
                "RightToes",
            ],
            NameFamily::Mixamo => [
                "Hips",
                "Neck",
                "Head",
                "LeftShoulder",
                "LeftArm",
                "LeftForeArm",
                "LeftHand",
                "RightShoulder",
                "RightArm",
                "RightForeArm",
                "RightHand",
                "LeftUpLeg",
                "LeftLeg",
                "LeftFoot",
                "LeftToeBase",
                "RightUpLeg",
                "RightLeg",
                "RightFoot",
                "RightToeBase",
            ],
            NameFamily::UeMannequin => [
                "pelvis",
                "neck_01",
                "head",
                "clavicle_l",
                "upperarm_l",
                "lowerarm_l",
                "hand_l",
                "clavicle_r",
                "upperarm_r",
                "lowerarm_r",
                "hand_r",
                "thigh_l",
                "calf_l",
                "foot_l",
                "ball_l",
                "thigh_r",
                "calf_r",
                "foot_r",
                "ball_r",
            ],
            NameFamily::Xsens => [
                "Hips",
                "Neck",
                "Head",
                "LeftCollar",
                "LeftShoulder",
                "LeftElbow",
                "LeftWrist",
                "RightCollar",
                "RightShoulder",
                "RightElbow",
                "RightWrist",
                "LeftHip",
                "LeftKnee",
                "LeftAnkle",
                "LeftToe",
                "RightHip",
                "RightKnee",
                "RightAnkle",
                "RightToe",
            ],
            NameFamily::BandaiNamco => [
                "Hips",
                "Neck",
                "Head",
                "Shoulder_L",
                "UpperArm_L",
                "LowerArm_L",
                "Hand_L",
                "Shoulder_R",
                "UpperArm_R",
                "LowerArm_R",
                "Hand_R",
                "UpperLeg_L",
                "LowerLeg_L",
                "Foot_L",
                "Toes_L",
                "UpperLeg_R",
                "LowerLeg_R",
                "Foot_R",
                "Toes_R",
            ],
        }
    }

    /// The family whose names most of `names` match (normalised), if at least 2 match (the
    /// first of equals in [`NameFamily::ALL`] order).
    pub fn detect<S: AsRef<str>>(names: &[S]) -> Option<NameFamily> {
        let norm: Vec<String> = names.iter().map(|n| normalize_name(n.as_ref())).collect();
        let mut best = None;
        let mut best_hits = 1;
        for f in NameFamily::ALL {
            let hits = f
                .slot_names()
                .iter()
                .filter(|s| norm.contains(&normalize_name(s)))
                .count();
            if hits > best_hits {
                best_hits = hits;
                best = Some(f);
            }
        }
        best
    }

    /// Slot of each name under this family (`None` for a name it does not know).
    pub(super) fn slots_of<S: AsRef<str>>(self, names: &[S]) -> Vec<Option<usize>> {
        let table = self.slot_names().map(normalize_name);
        names
            .iter()
            .map(|n| {
                let n = normalize_name(n.as_ref());
                table.iter().position(|t| *t == n)
            })
            .collect()
    }
}

/// A bone name for matching: what follows the last `:` or `|`, a `mixamorig` prefix (with its
/// digits) dropped, lower case, letters and digits only.
pub fn normalize_name(name: &str) -> String {
    let tail = name.rsplit([':', '|']).next().unwrap_or(name);
    let mut s: String = tail
        .chars()
        .filter(|c| c.is_alphanumeric())
        .flat_map(char::to_lowercase)
        .collect();
    if let Some(rest) = s.strip_prefix("mixamorig") {
        let rest = rest.trim_start_matches(|c: char| c.is_ascii_digit());
        if !rest.is_empty() {
            s = rest.to_owned();
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn name_normalisation() {
        assert_eq!(normalize_name("mixamorig:LeftArm"), "leftarm");
        assert_eq!(normalize_name("mixamorig1:LeftArm"), "leftarm");
        assert_eq!(normalize_name("mixamorig_LeftArm"), "leftarm");
        assert_eq!(normalize_name("Armature|upperarm_l"), "upperarml");
        assert_eq!(normalize_name("Left Upper-Arm"), "leftupperarm");
    }
}
