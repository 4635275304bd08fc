//! The bit writer of the deflate streams and its hot loop, the literals of a block.

/// Bits packed least significant first, as deflate stores them, into a buffer kept 8 bytes
/// ahead of what is written so that whole bytes leave the accumulator with one store.
pub(super) struct BitWriter {
    pub(super) out: Vec<u8>,
    pub(super) pos: usize,
    pub(super) acc: u64,
    pub(super) n: u32,
}

impl BitWriter {
    pub(super) fn with_capacity(bytes: usize) -> Self {
        BitWriter { out: vec![0; bytes + 16], pos: 0, acc: 0, n: 0 }
    }

    /// Room for at least ``bytes`` more bytes.
    pub(super) fn reserve(&mut self, bytes: usize) {
        if self.pos + bytes + 16 > self.out.len() {
            self.out.resize((self.pos + bytes + 16).max(2 * self.out.len()), 0);
        }
    }

    /// Adds up to 56 - n bits (callers add at most 32 between flushes).
    #[inline(always)]
    pub(super) fn put(&mut self, bits: u64, len: u32) {
        self.acc |= bits << self.n;
        self.n += len;
    }

    /// Moves the accumulator's whole bytes to the buffer.
    #[inline(always)]
    pub(super) fn flush(&mut self) {
        self.out[self.pos..self.pos + 8].copy_from_slice(&self.acc.to_le_bytes());
        let bytes = self.n / 8;
        self.pos += bytes as usize;
        self.acc = if bytes == 8 { 0 } else { self.acc >> (8 * bytes) };
        self.n -= 8 * bytes;
    }

    pub(super) fn put_flush(&mut self, bits: u64, len: u32) {
        self.put(bits, len);
        self.flush();
    }

    /// Pads to a byte boundary and returns the bytes written.
    pub(super) fn finish(mut self) -> Vec<u8> {
        self.flush();
        if self.n > 0 {
            self.out[self.pos] = self.acc as u8;
            self.pos += 1;
        }
        self.out.truncate(self.pos);
        self.out
    }
}

/// Literal codes for ``data``, two pairs of bytes to a flush: ``pair[a | b << 8]`` holds the
/// codes of bytes a then b in its low 24 bits and their total length above. The writer's state
/// is kept in registers for the loop (through memory it would add a store and a load to every
/// step of the chain of shifts).
#[inline(always)]
pub(super) fn put_literals(w: &mut BitWriter, data: &[u8], pair: &[u32; 1 << 16]) {
    // at most 6 bytes leave per 4 literals, each flush writes 8
    assert!(w.pos + 2 * data.len() + 16 <= w.out.len(), "the writer reserves room for a block");
    let (mut acc, mut n, mut pos) = (w.acc, w.n, w.pos);
    let out = w.out.as_mut_ptr();
    let mut quads = data.chunks_exact(4);
    for q in &mut quads {
        let p = pair[u16::from_le_bytes([q[0], q[1]]) as usize];
        let r = pair[u16::from_le_bytes([q[2], q[3]]) as usize];
        acc |= ((p & 0xff_ffff) as u64) << n;
        n += p >> 24;
        acc |= ((r & 0xff_ffff) as u64) << n;
        n += r >> 24; // n < 8 + 48
                      // SAFETY: pos + 8 <= out.len() by the assertion, as pos grows by at most 6 a step
        unsafe { out.add(pos).cast::<u64>().write_unaligned(acc.to_le()) };
        let bytes = n / 8;
        pos += bytes as usize;
        acc >>= 8 * bytes;
        n -= 8 * bytes;
    }
    (w.acc, w.n, w.pos) = (acc, n, pos);
    for &v in quads.remainder() {
        // a single byte: its code is the low half of the pair (v, v)
        let p = pair[v as usize | ((v as usize) << 8)];
        let len = (p >> 24) / 2;
        w.put_flush((p & ((1 << len) - 1)) as u64, len);
    }
}
