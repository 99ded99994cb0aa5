//! The skeleton: joints in file order (parents first), their OFFSETs and channel layouts.

use std::collections::HashMap;

use glam::DVec3;

use crate::error::CoreError;

/// A coordinate axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Axis {
    /// X.
    X,
    /// Y (up).
    Y,
    /// Z.
    Z,
}

impl Axis {
    /// 0 for X, 1 for Y, 2 for Z.
    #[must_use]
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }

    /// The axis letter, as written in BVH channel names.
    #[must_use]
    pub fn letter(self) -> char {
        match self {
            Axis::X => 'X',
            Axis::Y => 'Y',
            Axis::Z => 'Z',
        }
    }
}

/// One BVH channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// `Xposition`, `Yposition` or `Zposition`: replaces that OFFSET component.
    Position(Axis),
    /// `Xrotation`, `Yrotation` or `Zrotation`: degrees about that axis.
    Rotation(Axis),
}

impl Channel {
    /// Parse a channel name such as `Zrotation` (case-insensitive, as files in the wild vary).
    #[must_use]
    pub fn from_name(name: &str) -> Option<Channel> {
        let lower = name.to_ascii_lowercase();
        let axis = match lower.as_bytes().first()? {
            b'x' => Axis::X,
            b'y' => Axis::Y,
            b'z' => Axis::Z,
            _ => return None,
        };
        match &lower[1..] {
            "position" => Some(Channel::Position(axis)),
            "rotation" => Some(Channel::Rotation(axis)),
            _ => None,
        }
    }

    /// The canonical BVH name of the channel.
    #[must_use]
    pub fn name(self) -> String {
        match self {
            Channel::Position(a) => format!("{}position", a.letter()),
            Channel::Rotation(a) => format!("{}rotation", a.letter()),
        }
    }
}

/// A ROOT or JOINT.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// The name as written in the file (trimmed); may contain `:`, `-` or spaces.
    pub name: String,
    /// Index of the parent joint; `None` for a root.
    pub parent: Option<usize>,
    /// The OFFSET, in the file's units.
    pub offset: DVec3,
    /// The joint's channels, in file order.
    pub channels: Vec<Channel>,
    /// Index of this joint's first channel within a frame's values.
    pub first_channel: usize,
}

impl Joint {
    /// The rotation axes in channel order, with each one's channel index within the frame.
    pub fn rotation_channels(&self) -> impl Iterator<Item = (Axis, usize)> + '_ {
        self.channels
            .iter()
            .enumerate()
            .filter_map(|(k, c)| match c {
                Channel::Rotation(a) => Some((*a, self.first_channel + k)),
                Channel::Position(_) => None,
            })
    }

    /// The position axes, with each one's channel index within the frame.
    pub fn position_channels(&self) -> impl Iterator<Item = (Axis, usize)> + '_ {
        self.channels
            .iter()
            .enumerate()
            .filter_map(|(k, c)| match c {
                Channel::Position(a) => Some((*a, self.first_channel + k)),
                Channel::Rotation(_) => None,
            })
    }
}

/// An End Site: the tip of a bone, with an OFFSET from its parent joint and no channels.
#[derive(Debug, Clone, PartialEq)]
pub struct EndSite {
    /// The joint the End Site hangs from.
    pub parent: usize,
    /// The OFFSET from the parent.
    pub offset: DVec3,
}

/// Joints in file (depth-first) order, so every parent comes before its children.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Skeleton {
    /// ROOT and JOINT entries in file order.
    pub joints: Vec<Joint>,
    /// End Sites in file order.
    pub end_sites: Vec<EndSite>,
}

impl Skeleton {
    /// A skeleton in the layout recorders write: the root with `Xposition Yposition
    /// Zposition Zrotation Xrotation Yrotation`, every other joint `Zrotation Xrotation
    /// Yrotation`. `parents[j]` comes before `j` (`None` for the one root, joint 0); `offsets`
    /// are relative to the parent (the root's is written as zero: its position channels
    /// replace it); names become single tokens (whitespace to `_`, empty to `bone`).
    ///
    /// # Errors
    /// [`CoreError::InvalidArgument`] naming the joint for mismatched lengths, a second root,
    /// a parent after its child, a non-finite offset, or an End Site on no joint.
    pub fn from_bones(
        names: &[String],
        parents: &[Option<usize>],
        offsets: &[DVec3],
        end_sites: &[(usize, DVec3)],
    ) -> Result<Skeleton, CoreError> {
        use Axis::{X, Y, Z};
        let bad = |m: String| Err(CoreError::InvalidArgument(m));
        if names.len() != parents.len() || names.len() != offsets.len() || names.is_empty() {
            return bad(format!(
                "{} names, {} parents and {} offsets: one each per bone, at least one bone",
                names.len(),
                parents.len(),
                offsets.len()
            ));
        }
        let mut joints = Vec::with_capacity(names.len());
        for (j, ((name, &parent), &offset)) in names.iter().zip(parents).zip(offsets).enumerate() {
            match parent {
                None if j != 0 => return bad(format!("bone {j} ({name:?}) is a second root")),
                Some(_) if j == 0 => return bad(format!("bone 0 ({name:?}) must be the root")),
                Some(p) if p >= j => {
                    return bad(format!(
                        "bone {j} ({name:?}) has parent {p}: parents must come first"
                    ));
                }
                _ => {}
            }
            if !offset.is_finite() {
                return bad(format!("bone {j} ({name:?}) has offset {offset}"));
            }
            let token = name.split_whitespace().collect::<Vec<_>>().join("_");
            let channels = if parent.is_none() {
                vec![
                    Channel::Position(X),
                    Channel::Position(Y),
                    Channel::Position(Z),
                    Channel::Rotation(Z),
                    Channel::Rotation(X),
                    Channel::Rotation(Y),
                ]
            } else {
                vec![
                    Channel::Rotation(Z),
                    Channel::Rotation(X),
                    Channel::Rotation(Y),
                ]
            };
            joints.push(Joint {
                name: if token.is_empty() {
                    "bone".into()
                } else {
                    token
                },
                parent,
                offset: if parent.is_none() {
                    DVec3::ZERO
                } else {
                    offset
                },
                channels,
                first_channel: 0,
            });
        }
        let mut ends = Vec::with_capacity(end_sites.len());
        for &(parent, offset) in end_sites {
            if parent >= joints.len() || !offset.is_finite() {
                return bad(format!("an End Site on bone {parent} at {offset}"));
            }
            ends.push(EndSite { parent, offset });
        }
        let mut sk = Skeleton {
            joints,
            end_sites: ends,
        };
        sk.renumber_channels();
        Ok(sk)
    }

    /// Number of joints (End Sites excluded).
    #[must_use]
    pub fn num_joints(&self) -> usize {
        self.joints.len()
    }

    /// Total channel count of one frame.
    #[must_use]
    pub fn num_channels(&self) -> usize {
        self.joints.iter().map(|j| j.channels.len()).sum()
    }

    /// Parent indices, -1 for roots.
    #[must_use]
    pub fn parents(&self) -> Vec<i32> {
        self.joints
            .iter()
            .map(|j| {
                j.parent
                    .map_or(-1, |p| i32::try_from(p).unwrap_or(i32::MAX))
            })
            .collect()
    }

    /// Joint names in order.
    #[must_use]
    pub fn joint_names(&self) -> Vec<String> {
        self.joints.iter().map(|j| j.name.clone()).collect()
    }

    /// The index of the joint with this name.
    #[must_use]
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Multiply every OFFSET (End Sites included) by `factor`.
    pub fn scale(&mut self, factor: f64) {
        for j in &mut self.joints {
            j.offset *= factor;
        }
        for e in &mut self.end_sites {
            e.offset *= factor;
        }
    }

    /// Recompute `first_channel` from the channel lists (after edits).
    pub fn renumber_channels(&mut self) {
        let mut next = 0;
        for j in &mut self.joints {
            j.first_channel = next;
            next += j.channels.len();
        }
    }

    /// For each joint of `reference`, the index of the joint of `self` that plays its part.
    ///
    /// `rename` maps this skeleton's joint names to the reference's names (names not in the map
    /// are kept). The two skeletons must have the same joints and the same parent of every
    /// joint; the order may differ.
    ///
    /// # Errors
    /// [`CoreError::SkeletonMismatch`] naming the first joint that is missing, extra or has
    /// another parent.
    pub fn match_to(
        &self,
        reference: &Skeleton,
        rename: &HashMap<String, String>,
    ) -> Result<Vec<usize>, CoreError> {
        let mapped: Vec<&str> = self
            .joints
            .iter()
            .map(|j| rename.get(&j.name).map_or(j.name.as_str(), String::as_str))
            .collect();
        let mut by_name: HashMap<&str, usize> = HashMap::with_capacity(mapped.len());
        for (i, n) in mapped.iter().enumerate() {
            if by_name.insert(n, i).is_some() {
                return Err(CoreError::SkeletonMismatch(format!(
                    "joint name '{n}' appears twice after renaming"
                )));
            }
        }
        let mut out = Vec::with_capacity(reference.joints.len());
        for rj in &reference.joints {
            let Some(&i) = by_name.get(rj.name.as_str()) else {
                return Err(CoreError::SkeletonMismatch(format!(
                    "joint '{}' of the reference skeleton is missing",
                    rj.name
                )));
            };
            let ref_parent = rj.parent.map(|p| reference.joints[p].name.as_str());
            let parent = self.joints[i].parent.map(|p| mapped[p]);
            if ref_parent != parent {
                return Err(CoreError::SkeletonMismatch(format!(
                    "joint '{}' has parent {} but the reference skeleton has {}",
                    rj.name,
                    parent.map_or_else(|| "none (a root)".to_string(), |p| format!("'{p}'")),
                    ref_parent.map_or_else(|| "none (a root)".to_string(), |p| format!("'{p}'")),
                )));
            }
            out.push(i);
        }
        if self.joints.len() != reference.joints.len() {
            let extra = mapped
                .iter()
                .find(|n| reference.joint_index(n).is_none())
                .map_or_else(String::new, |n| format!(" (for example '{n}')"));
            return Err(CoreError::SkeletonMismatch(format!(
                "{} joints where the reference skeleton has {}{extra}",
                self.joints.len(),
                reference.joints.len()
            )));
        }
        Ok(out)
    }
}
