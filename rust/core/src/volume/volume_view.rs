//! The reconstructed volume as hole filling reads it: values, accumulation and the filled mask
//! (a leaf module shared by the hole-filling methods and STICK's scans).

use super::pixel::Pixel;

/// Read-only views of a volume's values, accumulation and filled mask, with its dimensions.
pub(super) struct Volume<'a, T, A = f32> {
    pub data: &'a [T],
    pub acc: &'a [A],
    /// 1 where a pixel reached the voxel (acc != 0)
    pub filled: &'a [u8],
    pub dims: [i32; 3],
    pub comps: usize,
}

impl<T: Pixel, A> Volume<'_, T, A> {
    #[inline]
    pub fn inside(&self, x: i32, y: i32, z: i32) -> bool {
        x >= 0 && y >= 0 && z >= 0 && x < self.dims[0] && y < self.dims[1] && z < self.dims[2]
    }
    #[inline]
    pub fn index(&self, x: i32, y: i32, z: i32) -> usize {
        ((z * self.dims[1] + y) * self.dims[0] + x) as usize
    }
}
