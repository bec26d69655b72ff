//! Adaptive binary arithmetic coding (SPEC.md §5.3.1): a 32-bit interval coder in the
//! style of Witten, Neal & Cleary (1987) with bit-wise renormalisation ("follow bits"
//! for the straddling case), 16-bit probabilities, and adaptive binary models.
//!
//! Termination writes the two bits that pick a quarter inside the final interval, pads
//! with zeros to a byte and then drops trailing zero bytes: the decoder reads zeros past
//! the end of its data, so a packet pays at most ≈ 2 bits + padding for termination.

/// Probability scale: probabilities are p0 / 2^16 with 1 ≤ p0 ≤ 2^16 − 1.
const PROB_BITS: u32 = 16;
const HALF: u32 = 1 << 31;
const QUARTER: u32 = 1 << 30;

/// An adaptive binary model: a Krichevsky–Trofimov-like estimate from halved counts,
/// kept in units of 1/2 so the estimate is (n0 + ½)/(n0 + n1 + 1). Counts are halved when
/// their sum passes `LIMIT`, so the model follows changing statistics over ≈ 30 symbols
/// while adapting fast at the start of a context's life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BitModel {
    c0: u16,
    c1: u16,
}

impl Default for BitModel {
    fn default() -> Self {
        BitModel { c0: 1, c1: 1 }
    }
}

impl BitModel {
    const LIMIT: u16 = 60;

    /// A model with a prior: `zeros` and `ones` half-counts (both ≥ 1).
    pub const fn with_prior(zeros: u16, ones: u16) -> BitModel {
        BitModel {
            c0: if zeros == 0 { 1 } else { zeros },
            c1: if ones == 0 { 1 } else { ones },
        }
    }

    /// P(bit = 0) in units of 2^-16, clamped away from 0 and 1.
    pub fn p0(&self) -> u32 {
        let total = self.c0 as u32 + self.c1 as u32;
        let p = ((self.c0 as u32) << PROB_BITS) / total.max(1);
        p.clamp(32, (1 << PROB_BITS) - 32)
    }

    pub fn update(&mut self, bit: bool) {
        if bit {
            self.c1 = self.c1.saturating_add(2);
        } else {
            self.c0 = self.c0.saturating_add(2);
        }
        if self.c0.saturating_add(self.c1) > Self::LIMIT {
            self.c0 = self.c0.div_ceil(2);
            self.c1 = self.c1.div_ceil(2);
        }
    }

    /// The information content of coding `bit` with this model, in bits.
    pub fn cost(&self, bit: bool) -> f64 {
        // The rate controller prices every candidate coding bit by bit: a table of the
        // few count pairs a model can hold saves the logarithm (the same values).
        let (c0, c1) = (self.c0 as usize, self.c1 as usize);
        if c0 < COST_TABLE_SIDE && c1 < COST_TABLE_SIDE {
            let table = COST_TABLE.get_or_init(|| {
                (0..COST_TABLE_SIDE * COST_TABLE_SIDE)
                    .map(|i| {
                        let model = BitModel {
                            c0: (i / COST_TABLE_SIDE) as u16,
                            c1: (i % COST_TABLE_SIDE) as u16,
                        };
                        [model.computed_cost(false), model.computed_cost(true)]
                    })
                    .collect()
            });
            if let Some(costs) = table.get(c0 * COST_TABLE_SIDE + c1) {
                return costs[bit as usize];
            }
        }
        self.computed_cost(bit)
    }

    fn computed_cost(&self, bit: bool) -> f64 {
        let p0 = self.p0() as f64 / (1u32 << PROB_BITS) as f64;
        let p = if bit { 1.0 - p0 } else { p0 };
        -p.log2()
    }
}

/// Counts below this (both) are priced from [`COST_TABLE`]: an adapted model's counts
/// stay at most `LIMIT` + 2.
const COST_TABLE_SIDE: usize = BitModel::LIMIT as usize + 3;

/// Per count pair (c0, c1), the cost of a 0 and of a 1.
static COST_TABLE: std::sync::OnceLock<Vec<[f64; 2]>> = std::sync::OnceLock::new();

/// Cost in bits of a raw (p = ½) bit.
pub const RAW_BIT_COST: f64 = 1.0;

/// The last value of the 0-interval in [low, high] for P(0) = p0 / 2^16 (p0 clamped to
/// 32 ..= 2^16 − 32): one function, so that encoder and decoder split alike. The interval
/// is > 2^30 after renormalisation, so both sub-intervals are non-empty.
#[inline]
fn split_point(low: u32, high: u32, p0: u32) -> u32 {
    let p0 = p0.clamp(32, (1 << PROB_BITS) - 32);
    let range = (high - low) as u64 + 1;
    low + ((range * p0 as u64) >> PROB_BITS) as u32 - 1
}

#[derive(Debug, Clone, Default)]
pub struct Encoder {
    low: u32,
    high: u32,
    follow: u32,
    out: Vec<u8>,
    /// Bits collected for the current output byte, MSB first.
    acc: u8,
    nbits: u8,
}

impl Encoder {
    pub fn new() -> Encoder {
        Encoder {
            low: 0,
            high: u32::MAX,
            ..Encoder::default()
        }
    }

    fn put_bit(&mut self, bit: bool) {
        self.acc = (self.acc << 1) | bit as u8;
        self.nbits += 1;
        if self.nbits == 8 {
            self.out.push(self.acc);
            self.acc = 0;
            self.nbits = 0;
        }
    }

    fn put_with_follow(&mut self, bit: bool) {
        self.put_bit(bit);
        while self.follow > 0 {
            self.put_bit(!bit);
            self.follow -= 1;
        }
    }

    /// Codes `bit` with P(0) = p0 / 2^16.
    pub fn encode_p(&mut self, bit: bool, p0: u32) {
        let split = split_point(self.low, self.high, p0);
        if bit {
            self.low = split + 1;
        } else {
            self.high = split;
        }
        loop {
            if self.high < HALF {
                self.put_with_follow(false);
            } else if self.low >= HALF {
                self.put_with_follow(true);
                self.low -= HALF;
                self.high -= HALF;
            } else if self.low >= QUARTER && self.high < HALF + QUARTER {
                self.follow += 1;
                self.low -= QUARTER;
                self.high -= QUARTER;
            } else {
                break;
            }
            self.low <<= 1;
            self.high = (self.high << 1) | 1;
        }
    }

    pub fn encode(&mut self, bit: bool, model: &mut BitModel) {
        self.encode_p(bit, model.p0());
        model.update(bit);
    }

    pub fn encode_raw(&mut self, bit: bool) {
        self.encode_p(bit, 1 << (PROB_BITS - 1));
    }

    /// Terminates and returns the coded bytes (trailing zero bytes dropped).
    pub fn finish(mut self) -> Vec<u8> {
        // After renormalisation low < ½ ≤ high and either low < ¼ or high ≥ ¾, so the
        // value ¼ (bits 01) or ½ (bits 10) followed by zeros lies inside the interval.
        self.follow += 1;
        if self.low < QUARTER {
            self.put_with_follow(false);
        } else {
            self.put_with_follow(true);
        }
        while self.nbits != 0 {
            self.put_bit(false);
        }
        while self.out.last() == Some(&0) {
            self.out.pop();
        }
        self.out
    }
}

#[derive(Debug, Clone)]
pub struct Decoder<'a> {
    data: &'a [u8],
    /// Next bit position to read.
    bitpos: usize,
    low: u32,
    high: u32,
    value: u32,
}

impl<'a> Decoder<'a> {
    pub fn new(data: &'a [u8]) -> Decoder<'a> {
        let mut d = Decoder {
            data,
            bitpos: 0,
            low: 0,
            high: u32::MAX,
            value: 0,
        };
        for _ in 0..32 {
            d.value = (d.value << 1) | d.next_bit();
        }
        d
    }

    /// Bits past the end of the data read as 0 (the encoder dropped them).
    fn next_bit(&mut self) -> u32 {
        let byte = self.data.get(self.bitpos / 8).copied().unwrap_or(0);
        let bit = (byte >> (7 - (self.bitpos % 8))) & 1;
        self.bitpos = self.bitpos.saturating_add(1);
        bit as u32
    }

    /// Whether the decoder has read more than `slack` bits past the data's end: a sign
    /// that the data was cut or corrupt (the encoder's own data never needs more than 32).
    pub fn overran(&self, slack: usize) -> bool {
        self.bitpos > self.data.len().saturating_mul(8).saturating_add(32 + slack)
    }

    /// Bits of data beyond what the decoded symbols needed. The encoder's termination
    /// leaves at most 2 bits + 7 of padding, so more than ≈ 16 means the data was not
    /// what was coded (a corruption the CRC missed, or a forged packet).
    pub fn unused_bits(&self) -> usize {
        (self.data.len() * 8).saturating_sub(self.bitpos.saturating_sub(32))
    }

    pub fn decode_p(&mut self, p0: u32) -> bool {
        let split = split_point(self.low, self.high, p0);
        let bit = self.value > split;
        if bit {
            self.low = split + 1;
        } else {
            self.high = split;
        }
        loop {
            if self.high < HALF {
                // nothing to subtract
            } else if self.low >= HALF {
                self.low -= HALF;
                self.high -= HALF;
                self.value -= HALF;
            } else if self.low >= QUARTER && self.high < HALF + QUARTER {
                self.low -= QUARTER;
                self.high -= QUARTER;
                self.value -= QUARTER;
            } else {
                break;
            }
            self.low <<= 1;
            self.high = (self.high << 1) | 1;
            self.value = (self.value << 1) | self.next_bit();
        }
        bit
    }

    pub fn decode(&mut self, model: &mut BitModel) -> bool {
        let bit = self.decode_p(model.p0());
        model.update(bit);
        bit
    }

    pub fn decode_raw(&mut self) -> bool {
        self.decode_p(1 << (PROB_BITS - 1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn tabled_costs_are_the_computed_ones_bit_for_bit() {
        for c0 in 0..COST_TABLE_SIDE as u16 + 5 {
            for c1 in 0..COST_TABLE_SIDE as u16 + 5 {
                let model = BitModel { c0, c1 };
                for bit in [false, true] {
                    assert_eq!(
                        model.cost(bit).to_bits(),
                        model.computed_cost(bit).to_bits(),
                        "({c0}, {c1}) {bit}"
                    );
                }
            }
        }
    }

    fn round_trip(bits: &[(bool, u8)]) {
        let mut models = [BitModel::default(); 4];
        let mut enc = Encoder::new();
        for &(b, ctx) in bits {
            let m = &mut models[(ctx % 4) as usize];
            enc.encode(b, m);
        }
        let data = enc.finish();
        let mut models = [BitModel::default(); 4];
        let mut dec = Decoder::new(&data);
        for (i, &(b, ctx)) in bits.iter().enumerate() {
            let m = &mut models[(ctx % 4) as usize];
            assert_eq!(dec.decode(m), b, "bit {i}");
        }
        assert!(dec.unused_bits() <= 9, "{} unused bits", dec.unused_bits());
    }

    #[test]
    fn skewed_source_compresses() {
        // 2000 bits with P(1) = 1/32: entropy ≈ 0.2 bit/bit → ≈ 50 bytes.
        let mut bits = Vec::new();
        let mut x: u32 = 12345;
        for _ in 0..2000 {
            x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
            bits.push(((x >> 16).is_multiple_of(32), 0u8));
        }
        round_trip(&bits);
        let mut m = BitModel::default();
        let mut enc = Encoder::new();
        for &(b, _) in &bits {
            enc.encode(b, &mut m);
        }
        let n = enc.finish().len();
        assert!(n < 70, "{n} bytes");
    }

    #[test]
    fn empty_and_tiny() {
        // Termination alone: the two bits "01", one byte.
        assert_eq!(Encoder::new().finish(), vec![0x40]);
        round_trip(&[(true, 0)]);
        round_trip(&[(false, 0)]);
    }

    proptest! {
        #[test]
        fn arbitrary_bits_round_trip(bits in proptest::collection::vec((any::<bool>(), any::<u8>()), 0..600)) {
            round_trip(&bits);
        }

        #[test]
        fn extreme_probabilities(bits in proptest::collection::vec(any::<bool>(), 0..300), p in 32u32..65504) {
            let mut enc = Encoder::new();
            for &b in &bits { enc.encode_p(b, p); }
            let data = enc.finish();
            let mut dec = Decoder::new(&data);
            for &b in &bits { prop_assert_eq!(dec.decode_p(p), b); }
        }

        #[test]
        fn garbage_never_panics(data in proptest::collection::vec(any::<u8>(), 0..64)) {
            let mut dec = Decoder::new(&data);
            let mut m = BitModel::default();
            for _ in 0..500 { dec.decode(&mut m); }
        }
    }
}
