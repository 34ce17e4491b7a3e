//! A field of clouds: the separate clouds of the top view (optical depth
//! projected along z, τ > 1), as 8-connected components of the silhouette
//! – two pixels touching at a corner belong to one cloud, since a cloud
//! seen from above is not cut by a diagonal. Every component counts,
//! however small.

use serde::Serialize;

use super::image::Mask;

/// The clouds of a top view.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Field {
    /// Neighbours that join pixels into one cloud (8: edges and corners).
    pub connectivity: u8,
    /// Separate clouds.
    pub count: usize,
    /// Their areas in world units², largest first.
    pub areas: Vec<f64>,
    pub largest: f64,
    /// The median area (the mean of the middle two for an even count).
    pub median: f64,
    pub largest_over_median: f64,
}

/// The pixel count of each 8-connected component of `mask`, in the order
/// their first pixel comes (row after row).
pub fn components(mask: &Mask) -> Vec<usize> {
    let (w, h) = (mask.width, mask.height);
    let mut seen = vec![false; w * h];
    let mut sizes = Vec::new();
    let mut stack = Vec::new();
    for start in 0..w * h {
        if !mask.data[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut size = 0;
        while let Some(n) = stack.pop() {
            size += 1;
            let (c, r) = (n % w, n / w);
            for dr in -1isize..=1 {
                for dc in -1isize..=1 {
                    let (cc, rr) = (c as isize + dc, r as isize + dr);
                    if cc < 0 || rr < 0 || cc >= w as isize || rr >= h as isize {
                        continue;
                    }
                    let m = cc as usize + w * rr as usize;
                    if mask.data[m] && !seen[m] {
                        seen[m] = true;
                        stack.push(m);
                    }
                }
            }
        }
        sizes.push(size);
    }
    sizes
}

/// The clouds of the top-view silhouette `mask`, a pixel being
/// `pixel_area` world units²; None when it holds no cloud.
pub fn measure(mask: &Mask, pixel_area: f64) -> Option<Field> {
    let mut areas: Vec<f64> = components(mask).into_iter().map(|n| n as f64 * pixel_area).collect();
    if areas.is_empty() {
        return None;
    }
    areas.sort_by(|a, b| b.total_cmp(a));
    let n = areas.len();
    let median = if n % 2 == 1 { areas[n / 2] } else { 0.5 * (areas[n / 2 - 1] + areas[n / 2]) };
    let largest = areas[0];
    Some(Field { connectivity: 8, count: n, largest, median, largest_over_median: largest / median, areas })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corners_join_and_gaps_separate() {
        // Row 0: ##.#   a diagonal joins (1,0)–(2,1); (3,0) touches (2,1) by a corner too.
        // Row 1: ..#.
        // Row 2: ....
        // Row 3: #..#
        let rows = ["##.#", "..#.", "....", "#..#"];
        let data: Vec<bool> = rows.iter().flat_map(|r| r.chars().map(|c| c == '#')).collect();
        let m = Mask { width: 4, height: 4, data };
        assert_eq!(components(&m), vec![4, 1, 1]);
        let f = measure(&m, 2.0).unwrap();
        assert_eq!((f.count, f.largest, f.median, f.largest_over_median), (3, 8.0, 2.0, 4.0));
        let empty = Mask { width: 3, height: 3, data: vec![false; 9] };
        assert!(measure(&empty, 1.0).is_none());
    }
}
