//! [`FrameIds`]: gaps in a camera's frame counter, which mean frames were lost.
//!
//! GigE Vision 1.x block ids are 16 bits and skip 0 when they wrap (65535 -> 1); GigE Vision
//! 2 and USB3 Vision count in 64 bits; V4L2 sequence numbers in 32. A counter that goes
//! backwards in any other way was reset (the camera restarted), which is not a loss.

/// What one frame id says about the frames before it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Seen {
    /// The first frame since [`FrameIds::reset`], or the one after the last.
    InOrder,
    /// This many frames between the last one and this one never arrived.
    Gap(u64),
    /// The same id again, or a counter that was reset; tracking restarts here.
    Restart,
}

/// Follows a camera's frame counter.
#[derive(Clone, Debug)]
pub struct FrameIds {
    /// Ids count modulo this (`None`: never wrap).
    modulus: Option<u64>,
    /// Whether 0 is skipped at the wrap.
    skip_zero: bool,
    last: Option<u64>,
}

impl FrameIds {
    /// GigE Vision block ids: 16 bits without 0, or wider when the camera sends more.
    pub fn gige() -> FrameIds {
        FrameIds {
            modulus: Some(1 << 16),
            skip_zero: true,
            last: None,
        }
    }

    /// A plain counter modulo `2^bits` (V4L2: 32).
    pub fn counter(bits: u32) -> FrameIds {
        FrameIds {
            modulus: (bits < 64).then(|| 1u64 << bits),
            skip_zero: false,
            last: None,
        }
    }

    /// Forgets the last id (at each acquisition start).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Takes the next frame's id.
    pub fn observe(&mut self, id: u64) -> Seen {
        let Some(last) = self.last.replace(id) else {
            return Seen::InOrder;
        };
        if id > last {
            return match id - last - 1 {
                0 => Seen::InOrder,
                n => Seen::Gap(n),
            };
        }
        // Backwards: a wrap if the counter is near its end and the id near its start.
        match self.modulus {
            Some(m) if last < m && id < m && last - id > m / 2 => {
                let first = u64::from(self.skip_zero);
                let steps = (m - 1 - last) + (id - first) + 1;
                match steps - 1 {
                    0 => Seen::InOrder,
                    n => Seen::Gap(n),
                }
            }
            _ => Seen::Restart,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consecutive_ids_are_in_order_and_gaps_are_counted() {
        let mut f = FrameIds::gige();
        assert_eq!(f.observe(10), Seen::InOrder);
        assert_eq!(f.observe(11), Seen::InOrder);
        assert_eq!(f.observe(14), Seen::Gap(2));
        assert_eq!(f.observe(15), Seen::InOrder);
        f.reset();
        assert_eq!(f.observe(3), Seen::InOrder);
    }

    #[test]
    fn gige_ids_wrap_past_65535_to_1() {
        let mut f = FrameIds::gige();
        f.observe(65534);
        assert_eq!(f.observe(65535), Seen::InOrder);
        assert_eq!(f.observe(1), Seen::InOrder);
        f.observe(65534);
        assert_eq!(f.observe(2), Seen::Gap(2), "65535 and 1 lost");
        // A camera that restarted its counter is not a 60000-frame loss.
        f.observe(500);
        assert_eq!(f.observe(3), Seen::Restart);
        assert_eq!(f.observe(4), Seen::InOrder);
        assert_eq!(f.observe(4), Seen::Restart);
    }

    #[test]
    fn plain_counters_wrap_through_zero() {
        let mut f = FrameIds::counter(32);
        f.observe(u32::MAX as u64);
        assert_eq!(f.observe(0), Seen::InOrder);
        f.observe(u32::MAX as u64 - 1);
        assert_eq!(f.observe(1), Seen::Gap(2));
        let mut wide = FrameIds::counter(64);
        wide.observe(1 << 40);
        assert_eq!(wide.observe((1 << 40) + 5), Seen::Gap(4));
        assert_eq!(wide.observe(0), Seen::Restart);
    }
}
