//! Length-limited Huffman codes and their canonical form, as deflate stores them.

/// Huffman code lengths (at most ``limit`` bits) for ``freq``; symbols of frequency 0 get 0.
/// With one used symbol it gets length 1 (and a second one is added where the code must be
/// complete, see ``complete``).
pub(super) fn code_lengths(freq: &[u32], limit: u8, complete: bool) -> Vec<u8> {
    let mut f: Vec<u64> = freq.iter().map(|&v| v as u64).collect();
    let used = f.iter().filter(|&&v| v > 0).count();
    if used == 0 {
        return vec![0; f.len()];
    }
    if used == 1 && complete {
        let other = if f[0] == 0 { 0 } else { 1 };
        f[other] = 1;
    }
    loop {
        let lengths = huffman(&f);
        if lengths.iter().all(|&l| l <= limit) {
            return lengths;
        }
        for v in f.iter_mut().filter(|v| **v > 0) {
            *v = (*v >> 1) | 1; // flatten the distribution until the deepest code fits
        }
    }
}

/// Unlimited Huffman code lengths by the two-queue method: the leaves sorted by frequency
/// (ties by symbol, so the code is deterministic) and the merged nodes, which are made in
/// order of weight, each merge taking the two lightest fronts.
fn huffman(freq: &[u64]) -> Vec<u8> {
    let mut leaves: Vec<(u64, usize)> = freq.iter().enumerate().filter(|(_, &v)| v > 0).map(|(s, &v)| (v, s)).collect();
    leaves.sort_unstable();
    let mut lengths = vec![0u8; freq.len()];
    let n = leaves.len();
    if n == 1 {
        lengths[leaves[0].1] = 1;
    }
    if n <= 1 {
        return lengths;
    }
    let mut weight: Vec<u64> = leaves.iter().map(|l| l.0).collect();
    let mut parent = vec![0usize; 2 * n - 1];
    let (mut leaf, mut merged) = (0, n);
    for node in n..2 * n - 1 {
        let mut lightest = || {
            let take_leaf = leaf < n && (merged >= node || weight[leaf] <= weight[merged]);
            let i = if take_leaf { leaf } else { merged };
            if take_leaf {
                leaf += 1;
            } else {
                merged += 1;
            }
            i
        };
        let (a, b) = (lightest(), lightest());
        weight.push(weight[a] + weight[b]);
        parent[a] = node;
        parent[b] = node;
    }
    // a node's parent comes after it: depths from the root (the last node) down
    let mut depth = vec![0u8; 2 * n - 1];
    for i in (0..2 * n - 2).rev() {
        depth[i] = depth[parent[i]].saturating_add(1);
    }
    for (i, &(_, s)) in leaves.iter().enumerate() {
        lengths[s] = depth[i];
    }
    lengths
}

/// Canonical codes for ``lengths``, bit-reversed for writing least significant bit first.
pub(super) fn canonical(lengths: &[u8]) -> Vec<u16> {
    let mut count = [0u16; 16];
    for &l in lengths {
        count[l as usize] += 1;
    }
    count[0] = 0;
    let mut next = [0u16; 16];
    let mut code = 0u16;
    for bits in 1..16 {
        code = (code + count[bits - 1]) << 1;
        next[bits] = code;
    }
    lengths
        .iter()
        .map(|&l| {
            if l == 0 {
                return 0;
            }
            let c = next[l as usize];
            next[l as usize] += 1;
            c.reverse_bits() >> (16 - l as u32)
        })
        .collect()
}
