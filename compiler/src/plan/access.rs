//! The bytes each schedule step reads and writes, exactly (a strided transfer touches its runs,
//! not the whole range it spans), and when two steps conflict. The prefetch order, the waits and
//! the race checker all decide with this one relation.

use super::schedule::{Engine, Region, Space, Step};

/// Bytes at `offset + i * stride .. + run` for `i < runs` in one space.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Bytes {
    /// memory space
    pub space: Space,
    /// first byte of the first run
    pub offset: usize,
    /// number of runs
    pub runs: usize,
    /// bytes per run
    pub run: usize,
    /// bytes from one run's start to the next
    pub stride: usize,
}

impl Bytes {
    /// A contiguous range.
    pub fn range(r: &Region) -> Bytes {
        Bytes {
            space: r.space,
            offset: r.offset,
            runs: 1,
            run: r.bytes,
            stride: r.bytes,
        }
    }

    fn end(&self) -> usize {
        self.offset + self.runs.saturating_sub(1) * self.stride + self.run
    }

    fn contiguous(&self) -> bool {
        self.runs <= 1 || self.stride <= self.run
    }

    /// Whether run `[s, e)` meets one of this pattern's runs.
    fn meets(&self, s: usize, e: usize) -> bool {
        if self.contiguous() {
            return s < self.end() && self.offset < e;
        }
        // the first run that ends after s
        let j = if s + 1 > self.offset + self.run {
            (s + 1 - self.offset - self.run).div_ceil(self.stride)
        } else {
            0
        };
        j < self.runs && self.offset + j * self.stride < e
    }

    /// Whether the two byte sets share a byte.
    pub fn overlaps(&self, other: &Bytes) -> bool {
        if self.space != other.space || self.run == 0 || other.run == 0 {
            return false;
        }
        if self.end() <= other.offset || other.end() <= self.offset {
            return false;
        }
        let (few, many) = if self.runs <= other.runs {
            (self, other)
        } else {
            (other, self)
        };
        if few.contiguous() {
            return many.meets(few.offset, few.end());
        }
        (0..few.runs).any(|i| {
            let s = few.offset + i * few.stride;
            many.meets(s, s + few.run)
        })
    }
}

/// What one step touches, and on which resource it runs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Access {
    /// the engine of a transfer; None for a kernel (the cluster's cores)
    pub engine: Option<Engine>,
    /// bytes read
    pub reads: Vec<Bytes>,
    /// bytes written
    pub writes: Vec<Bytes>,
}

impl Access {
    /// The bytes `step` reads and writes.
    pub fn of(step: &Step) -> Access {
        match step {
            Step::Dma {
                engine,
                from,
                to,
                strides,
                ..
            } => {
                let side = |r: &Region, stride: usize| Bytes {
                    space: r.space,
                    offset: r.offset,
                    runs: strides.chunks,
                    run: strides.chunk,
                    stride,
                };
                Access {
                    engine: Some(*engine),
                    reads: vec![side(from, strides.from_stride)],
                    writes: vec![side(to, strides.to_stride)],
                }
            }
            Step::Kernel { reads, writes, .. } => Access {
                engine: None,
                reads: reads.iter().map(Bytes::range).collect(),
                writes: vec![Bytes::range(writes)],
            },
        }
    }

    /// Whether the two steps touch a common byte that at least one of them writes: then they
    /// must not be in flight at the same time, and their order must not change.
    pub fn conflicts(&self, other: &Access) -> bool {
        let hits = |a: &[Bytes], b: &[Bytes]| a.iter().any(|x| b.iter().any(|y| x.overlaps(y)));
        hits(&self.writes, &other.writes)
            || hits(&self.writes, &other.reads)
            || hits(&self.reads, &other.writes)
    }

    /// Whether `self`, issued while transfer `earlier` may still be in flight, needs an explicit
    /// wait for it: a kernel always does; a transfer only on the other engine (each engine
    /// executes its queue in order, so a later transfer on the same engine starts after it).
    pub fn must_wait_for(&self, earlier: &Access) -> bool {
        (self.engine.is_none() || self.engine != earlier.engine) && self.conflicts(earlier)
    }
}
