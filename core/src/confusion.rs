//! A confusion matrix of terrain answers, `counts[truth][answer]` in
//! [`Terrain::ALL`] order (IS, LG, DS), with the paper's per-class score
//! and the one way it is printed. Every score of exohal uses these: a
//! run's per-step decisions, a vote over recorded outputs, a classifier
//! over a folder of pictures, a trained network's test set, a study
//! pooled over many recordings.

use crate::Terrain;
use std::fmt::Write as _;

/// `counts[truth][answer]`, classes in [`Terrain::ALL`] order.
pub type ConfusionCounts = [[u64; Terrain::COUNT]; Terrain::COUNT];

/// Counts one answer `answer` where the truth was `truth`.
pub fn count(counts: &mut ConfusionCounts, truth: Terrain, answer: Terrain) {
    counts[truth.index()][answer.index()] += 1;
}

/// Per-class precision, the paper's Eq. (11): `TP / (TP + FP)`, the share
/// of the answers of a class that were right; None for a class never
/// answered.
pub fn precision(counts: &ConfusionCounts) -> [Option<f64>; Terrain::COUNT] {
    std::array::from_fn(|answer| {
        let answered: u64 = counts.iter().map(|row| row[answer]).sum();
        (answered > 0).then(|| counts[answer][answer] as f64 / answered as f64)
    })
}

/// The share of all answers that were right; None without answers.
pub fn accuracy(counts: &ConfusionCounts) -> Option<f64> {
    let total: u64 = counts.iter().flatten().sum();
    let right: u64 = (0..Terrain::COUNT).map(|k| counts[k][k]).sum();
    (total > 0).then(|| right as f64 / total as f64)
}

/// Writes the matrix: a heading two spaces less indented than `indent`
/// naming what the columns are (`decided`, `predicted`), then a row per
/// true class starting with `indent`.
pub fn render(out: &mut String, counts: &ConfusionCounts, columns: &str, indent: &str) {
    let heading = &indent[indent.len().min(2)..];
    let _ = writeln!(
        out,
        "{heading}confusion (rows truth, columns {columns}; IS LG DS):"
    );
    for (terrain, row) in Terrain::ALL.iter().zip(counts) {
        let _ = writeln!(
            out,
            "{indent}{} {:>6} {:>6} {:>6}",
            terrain.abbreviation(),
            row[0],
            row[1],
            row[2]
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Terrain::{DeclineStairs as DS, InclineStairs as IS, LevelGround as LG};

    #[test]
    fn precision_is_the_share_of_a_class_s_answers_that_were_right() {
        let mut counts = ConfusionCounts::default();
        for (truth, answer, n) in [(IS, IS, 3), (LG, IS, 1), (LG, LG, 5), (DS, LG, 2)] {
            for _ in 0..n {
                count(&mut counts, truth, answer);
            }
        }
        assert_eq!(precision(&counts), [Some(0.75), Some(5.0 / 7.0), None]);
        assert_eq!(accuracy(&counts), Some(8.0 / 11.0));
        assert_eq!(accuracy(&ConfusionCounts::default()), None);
        let mut text = String::new();
        render(&mut text, &counts, "decided", "    ");
        assert_eq!(
            text,
            "  confusion (rows truth, columns decided; IS LG DS):\n    IS      3      0      0\n    LG      1      5      0\n    DS      0      2      0\n"
        );
    }
}
