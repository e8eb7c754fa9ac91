//! The model card (`<name>.json` next to `<name>.onnx`) and its checks against what this
//! daemon implements.

use std::path::Path;

use serde::Deserialize;
use sha2::{Digest, Sha256};

use crate::error::{Result, SolveError};
use crate::preprocess::{ORDER, PREPROCESS};

/// The graph contracts this daemon runs (`model/CONTRACT.md`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Contract {
    /// `mtpscnn-onnx/1`: one light direction per frame (`lights` `[B, Q, 3]`), zero padding
    /// along the frame axis.
    V1,
    /// `mtpscnn-onnx/2`: a light direction per pixel (`lights` `[B, Q, 3, H, W]`), circular
    /// padding along the frame axis.
    V2,
}

impl Contract {
    /// Every contract this daemon runs, oldest first.
    pub const ALL: [Contract; 2] = [Contract::V1, Contract::V2];

    /// The name cards use.
    pub fn name(self) -> &'static str {
        match self {
            Contract::V1 => "mtpscnn-onnx/1",
            Contract::V2 => "mtpscnn-onnx/2",
        }
    }

    /// The contract a card names, if this daemon runs it.
    pub fn parse(name: &str) -> Option<Contract> {
        Contract::ALL.into_iter().find(|c| c.name() == name)
    }

    /// Whether `lights` is a per-pixel map (v2) rather than one direction per frame.
    pub fn per_pixel_lights(self) -> bool {
        self == Contract::V2
    }

    /// What the card's `config` says about padding and lights under this contract.
    fn config(self) -> (&'static str, &'static str) {
        match self {
            Contract::V1 => ("zeros", "frame"),
            Contract::V2 => ("circular", "pixel"),
        }
    }
}

impl std::fmt::Display for Contract {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The network's configuration as the card gives it.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
pub struct Config {
    /// Feature channels.
    #[serde(default)]
    pub width: Option<usize>,
    /// Inter-frame kernel length M.
    #[serde(default)]
    pub m: Option<usize>,
    /// Intra-frame kernel size N.
    #[serde(default)]
    pub n: Option<usize>,
    /// Inter-frame blocks K.
    #[serde(default)]
    pub k: Option<usize>,
    /// Intra-frame blocks L.
    #[serde(default)]
    pub l: Option<usize>,
    /// Whether the masked lighting map is fed.
    #[serde(default)]
    pub mask: Option<bool>,
    /// Stage order (`T-IRFE-IAFE`, ...).
    #[serde(default)]
    pub stage_order: Option<String>,
    /// Padding of the inter-frame convolutions along the frame axis (`circular` under v2;
    /// absent on v1 cards).
    #[serde(default)]
    pub padding: Option<String>,
    /// What `lights` holds (`pixel` under v2; absent on v1 cards).
    #[serde(default)]
    pub lights: Option<String>,
}

/// A model card. Fields the daemon does not use stay as JSON for display.
#[derive(Clone, Debug, Deserialize)]
pub struct ModelCard {
    /// Graph contract, `mtpscnn-onnx/1` or `/2` ([`ModelCard::version`]).
    pub contract: String,
    /// Preprocessing, `rms-v1`.
    pub preprocess: String,
    /// Canonical image order, `azimuth-v1`.
    pub order: String,
    /// Spatial receptive radius in pixels: the halo tiles need.
    pub receptive_radius: usize,
    /// The network's configuration.
    #[serde(default)]
    pub config: Config,
    /// Number of parameters.
    #[serde(default)]
    pub parameters: Option<u64>,
    /// Which training profile made the weights (`cpu`, `paper`, or a placeholder's name).
    #[serde(default)]
    pub profile: Option<String>,
    /// Training run summary.
    #[serde(default)]
    pub training: serde_json::Value,
    /// Validation summary.
    #[serde(default)]
    pub validation: serde_json::Value,
    /// Any further fields (evaluations and notes), as JSON.
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
    /// Hex SHA-256 of the ONNX file.
    pub onnx_sha256: String,
}

impl ModelCard {
    /// Parses a card; `path` names it in errors.
    pub fn parse(json: &[u8], path: &Path) -> Result<ModelCard> {
        serde_json::from_slice(json).map_err(|e| SolveError::Card {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// The card's contract, when this daemon runs it.
    pub fn version(&self) -> Option<Contract> {
        Contract::parse(&self.contract)
    }

    /// Checks the card against this daemon and the ONNX bytes it describes: known contract
    /// (and a `config` that agrees with it), preprocessing and order, a receptive radius no
    /// smaller than the configuration implies, and the file hash.
    pub fn check(&self, onnx: &[u8], onnx_path: &Path) -> Result<()> {
        let refuse = |message: String| SolveError::Contract {
            path: onnx_path.to_path_buf(),
            message,
        };
        let Some(version) = self.version() else {
            let known: Vec<&str> = Contract::ALL.iter().map(|c| c.name()).collect();
            return Err(refuse(format!(
                "the card's contract is {:?}; this daemon implements {known:?}",
                self.contract
            )));
        };
        let (padding, lights) = version.config();
        for (what, got, want) in [
            ("padding", &self.config.padding, padding),
            ("lights", &self.config.lights, lights),
        ] {
            if got.as_deref().is_some_and(|g| g != want) {
                return Err(refuse(format!(
                    "the card's config has {what} {got:?}, but {version} means {want:?}"
                )));
            }
        }
        for (what, got, want) in [
            ("preprocess", &self.preprocess, PREPROCESS),
            ("order", &self.order, ORDER),
        ] {
            if got != want {
                return Err(refuse(format!(
                    "the card's {what} is {got:?}; this daemon implements {want:?}"
                )));
            }
        }
        if let (Some(l), Some(n)) = (self.config.l, self.config.n) {
            let needed = l * (n / 2);
            if self.receptive_radius < needed {
                return Err(refuse(format!(
                    "receptive_radius {} is less than L x (N // 2) = {needed}",
                    self.receptive_radius
                )));
            }
        }
        let hash = sha256_hex(onnx);
        if !hash.eq_ignore_ascii_case(self.onnx_sha256.trim()) {
            return Err(refuse(format!(
                "the file's sha256 is {hash}, the card says {}",
                self.onnx_sha256
            )));
        }
        Ok(())
    }

    /// The card's `evaluation` object (figures the Python side measured), or JSON null.
    pub fn evaluation(&self) -> &serde_json::Value {
        self.extra
            .get("evaluation")
            .unwrap_or(&serde_json::Value::Null)
    }

    /// The range of image counts the model was trained on (`training.images`, `"16-16"`,
    /// `"8-64"` or `"32"`), when the card says.
    pub fn trained_images(&self) -> Option<(usize, usize)> {
        let text = self.training.get("images")?.as_str()?;
        let (lo, hi) = text.split_once('-').unwrap_or((text, text));
        let (lo, hi) = (lo.trim().parse().ok()?, hi.trim().parse().ok()?);
        (lo <= hi && lo > 0).then_some((lo, hi))
    }

    /// Whether the card says the weights were never trained (a placeholder).
    pub fn is_untrained(&self) -> bool {
        let steps = self
            .training
            .get("steps")
            .and_then(serde_json::Value::as_u64);
        let placeholder = self
            .profile
            .as_deref()
            .is_some_and(|p| p.contains("placeholder") || p.contains("untrained"));
        placeholder || steps == Some(0)
    }
}

/// Lower-case hex SHA-256.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn card(extra: &str) -> Vec<u8> {
        format!(
            r#"{{"contract": "mtpscnn-onnx/1", "preprocess": "rms-v1", "order": "azimuth-v1",
               "receptive_radius": 3, "config": {{"n": 3, "l": 3}},
               "onnx_sha256": "{}" {extra}}}"#,
            sha256_hex(b"onnx")
        )
        .into_bytes()
    }

    #[test]
    fn a_good_card_passes() {
        let c = ModelCard::parse(&card(""), Path::new("m.json")).unwrap();
        c.check(b"onnx", Path::new("m.onnx")).unwrap();
        assert!(!c.is_untrained());
    }

    #[test]
    fn mismatches_are_named() {
        let c = ModelCard::parse(&card(""), Path::new("m.json")).unwrap();
        let e = c
            .check(b"other", Path::new("m.onnx"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("sha256") && e.contains("m.onnx"), "{e}");

        let mut c2 = c.clone();
        c2.order = "azimuth-v2".into();
        let e = c2
            .check(b"onnx", Path::new("m.onnx"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("order") && e.contains("azimuth-v2"), "{e}");

        let mut c3 = c.clone();
        c3.receptive_radius = 2;
        let e = c3
            .check(b"onnx", Path::new("m.onnx"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("receptive_radius"), "{e}");

        let e = ModelCard::parse(b"{\"contract\": 1}", Path::new("m.json")).unwrap_err();
        assert!(e.to_string().contains("m.json"), "{e}");

        let mut c4 = c.clone();
        c4.contract = "mtpscnn-onnx/3".into();
        let e = c4.check(b"onnx", Path::new("m.onnx")).unwrap_err();
        assert!(e.to_string().contains("mtpscnn-onnx/3"), "{e}");
    }

    #[test]
    fn both_contracts_load_and_the_config_must_agree() {
        let c = ModelCard::parse(&card(""), Path::new("m.json")).unwrap();
        assert_eq!(c.version(), Some(Contract::V1));
        let mut v2 = c.clone();
        v2.contract = "mtpscnn-onnx/2".into();
        v2.config.padding = Some("circular".into());
        v2.config.lights = Some("pixel".into());
        v2.check(b"onnx", Path::new("m.onnx")).unwrap();
        assert_eq!(v2.version(), Some(Contract::V2));
        assert!(Contract::V2.per_pixel_lights() && !Contract::V1.per_pixel_lights());
        // A v1 card that claims per-pixel lights, and a v2 card with zero padding.
        let mut bad = c.clone();
        bad.config.lights = Some("pixel".into());
        let e = bad.check(b"onnx", Path::new("m.onnx")).unwrap_err();
        assert!(e.to_string().contains("lights"), "{e}");
        let mut bad = v2.clone();
        bad.config.padding = Some("zeros".into());
        let e = bad.check(b"onnx", Path::new("m.onnx")).unwrap_err();
        assert!(e.to_string().contains("padding"), "{e}");
    }

    #[test]
    fn trained_image_counts_are_read() {
        let read = |images: &str| {
            let extra = format!(r#", "training": {{"images": "{images}"}}"#);
            ModelCard::parse(&card(&extra), Path::new("m.json"))
                .unwrap()
                .trained_images()
        };
        assert_eq!(read("16-16"), Some((16, 16)));
        assert_eq!(read("8-64"), Some((8, 64)));
        assert_eq!(read("32"), Some((32, 32)));
        assert_eq!(read("64-8"), None);
        assert_eq!(read("many"), None);
        let c = ModelCard::parse(&card(""), Path::new("m.json")).unwrap();
        assert_eq!(c.trained_images(), None);
    }

    #[test]
    fn untrained_cards_are_recognised() {
        let c = ModelCard::parse(&card(r#", "training": {"steps": 0}"#), Path::new("m.json"));
        assert!(c.unwrap().is_untrained());
        let c = ModelCard::parse(&card(r#", "profile": "placeholder""#), Path::new("m.json"));
        assert!(c.unwrap().is_untrained());
    }
}
