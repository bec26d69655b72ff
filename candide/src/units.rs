//! Named animation units (Candide-3 AUVs, R Appendix C) and MPEG-4 FAP units (FAPU).

use serde::{Deserialize, Serialize};

/// The 11 animation-unit vectors (AUVs) of Candide-3.1.6, by their AUV number.
/// The file lists them in another order (position 1 is AUV11): look positions up with
/// [`crate::Model::auv_position`], never assume position = number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Auv {
    /// AUV0, AU10: the paper's "raising upper lip".
    UpperLipRaiser,
    /// AUV2, AU20.
    LipStretcher,
    /// AUV3, AU4: the paper's "dropping of eyebrows".
    BrowLowerer,
    /// AUV5, AU2.
    OuterBrowRaiser,
    /// AUV6, AU42-45.
    EyesClosed,
    /// AUV7, AU7.
    LidTightener,
    /// AUV8, AU9.
    NoseWrinkler,
    /// AUV9, AU23/24.
    LipPresser,
    /// AUV10, AU5.
    UpperLidRaiser,
    /// AUV11, AU26/27: the paper's "dropping of jaw".
    JawDrop,
    /// AUV14, AU13/15.
    LipCornerDepressor,
}

impl Auv {
    pub const ALL: [Auv; 11] = [
        Auv::UpperLipRaiser,
        Auv::LipStretcher,
        Auv::BrowLowerer,
        Auv::OuterBrowRaiser,
        Auv::EyesClosed,
        Auv::LidTightener,
        Auv::NoseWrinkler,
        Auv::LipPresser,
        Auv::UpperLidRaiser,
        Auv::JawDrop,
        Auv::LipCornerDepressor,
    ];

    /// The paper's three units (jaw, upper lip, brows), in the paper's order.
    pub const PAPER: [Auv; 3] = [Auv::JawDrop, Auv::UpperLipRaiser, Auv::BrowLowerer];

    /// The eight units the tracker estimates by default.
    pub const TRACKED: [Auv; 8] = [
        Auv::JawDrop,
        Auv::UpperLipRaiser,
        Auv::BrowLowerer,
        Auv::EyesClosed,
        Auv::LipStretcher,
        Auv::LipCornerDepressor,
        Auv::OuterBrowRaiser,
        Auv::UpperLidRaiser,
    ];

    /// The values within which the unit draws a face (SPEC §5.5): the units are defined
    /// for 0..1 ("fully activated" = 1), a little below 0 absorbs a reference that is not
    /// neutral (for the jaw only -0.1: a jaw at rest is nearly closed); brows lowered
    /// past 0.45 fold over the upper lids (Candide-3.1.6 at 0.65 alone, earlier with the
    /// outer brows lowered).
    pub fn plausible_range(self) -> (f64, f64) {
        match self {
            Auv::JawDrop => (-0.1, 1.0),
            Auv::BrowLowerer => (-0.3, 0.45),
            _ => (-0.3, 1.0),
        }
    }

    /// The AUV number of R's Appendix C (the `AUVn` of the name comment).
    pub fn number(self) -> u32 {
        match self {
            Auv::UpperLipRaiser => 0,
            Auv::LipStretcher => 2,
            Auv::BrowLowerer => 3,
            Auv::OuterBrowRaiser => 5,
            Auv::EyesClosed => 6,
            Auv::LidTightener => 7,
            Auv::NoseWrinkler => 8,
            Auv::LipPresser => 9,
            Auv::UpperLidRaiser => 10,
            Auv::JawDrop => 11,
            Auv::LipCornerDepressor => 14,
        }
    }

    pub fn from_number(n: u32) -> Option<Auv> {
        Auv::ALL.into_iter().find(|a| a.number() == n)
    }

    /// A short name for files and tables (`jaw_drop`).
    pub fn name(self) -> &'static str {
        match self {
            Auv::UpperLipRaiser => "upper_lip_raiser",
            Auv::LipStretcher => "lip_stretcher",
            Auv::BrowLowerer => "brow_lowerer",
            Auv::OuterBrowRaiser => "outer_brow_raiser",
            Auv::EyesClosed => "eyes_closed",
            Auv::LidTightener => "lid_tightener",
            Auv::NoseWrinkler => "nose_wrinkler",
            Auv::LipPresser => "lip_presser",
            Auv::UpperLidRaiser => "upper_lid_raiser",
            Auv::JawDrop => "jaw_drop",
            Auv::LipCornerDepressor => "lip_corner_depressor",
        }
    }

    pub fn from_name(name: &str) -> Option<Auv> {
        Auv::ALL.into_iter().find(|a| a.name() == name)
    }
}

/// Antagonistic AU pairs (positive, negative): they move the same vertices in opposite,
/// nearly collinear directions, so they are never active together. Eyes closed and
/// upper lid raiser both move the upper lid (21/54: −0.062 vs +0.03 in y).
pub const ANTAGONISTIC_PAIRS: [(Auv, Auv); 1] = [(Auv::EyesClosed, Auv::UpperLidRaiser)];

/// MPEG-4 facial animation parameter units (R, Table 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fapu {
    /// MW: 31.x − 64.x.
    MouthWidth,
    /// MNS: 6.y − 87.y.
    MouthNoseSeparation,
    /// ENS: pupil.y − 6.y.
    EyeNoseSeparation,
    /// ES: distance between the pupils (magnitude).
    EyeSeparation,
    /// IRISD: 73.y − 74.y.
    IrisDiameter,
    /// AU: 1e-5 rad.
    AngleUnit,
}

impl Fapu {
    /// From the FAPU comment of a FAP unit (`MNS`, `MW`, ...).
    pub fn from_name(name: &str) -> Option<Fapu> {
        Some(match name.trim() {
            "MW" => Fapu::MouthWidth,
            "MNS" => Fapu::MouthNoseSeparation,
            "ENS" => Fapu::EyeNoseSeparation,
            "ES" => Fapu::EyeSeparation,
            "IRISD" => Fapu::IrisDiameter,
            "AU" => Fapu::AngleUnit,
            _ => return None,
        })
    }
}
