//! Lists of vehicle ids as people write them: single ids and inclusive
//! ranges separated by commas (`3,7-9`). The one parser and formatter of the
//! scenario key `external`, the launcher's `--external`, `--outside` and
//! `--vehicles`, and `replay --live`.

use crate::BadInput;

/// Parses `text` (`0-2,5,7-9`), at most `most` ids in all, counted before
/// any is listed, so `0-4294967295` costs nothing; sorted, an id listed
/// twice kept twice (whether that is an error is the caller's rule).
pub fn parse(text: &str, most: usize) -> Result<Vec<u32>, BadInput> {
    let id = |s: &str| {
        s.trim()
            .parse::<u32>()
            .map_err(|_| BadInput(format!("`{s}` is not a vehicle id")))
    };
    let mut ranges = Vec::new();
    let mut count = 0u64;
    for part in text.split(',') {
        let (first, last) = match part.split_once('-') {
            Some((a, b)) => (id(a)?, id(b)?),
            None => (id(part)?, id(part)?),
        };
        if last < first {
            return Err(BadInput(format!("empty vehicle range `{part}`")));
        }
        count += u64::from(last - first) + 1;
        ranges.push(first..=last);
    }
    if count > most as u64 {
        return Err(BadInput(format!(
            "`{text}` is {count} vehicles: at most {most}"
        )));
    }
    let mut ids: Vec<u32> = ranges.into_iter().flatten().collect();
    ids.sort_unstable();
    Ok(ids)
}

/// `ids` (sorted) as [`parse`] reads them: runs of consecutive ids as
/// `A-B`, separated by commas; no ids is the empty text.
pub fn format(ids: &[u32]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < ids.len() {
        let mut j = i;
        while j + 1 < ids.len() && ids[j + 1] == ids[j] + 1 {
            j += 1;
        }
        parts.push(match i == j {
            true => ids[i].to_string(),
            false => format!("{}-{}", ids[i], ids[j]),
        });
        i = j + 1;
    }
    parts.join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_read_back_what_they_show() {
        assert_eq!(parse("3", 10).unwrap(), [3]);
        assert_eq!(parse("0-2,5,7-8", 10).unwrap(), [0, 1, 2, 5, 7, 8]);
        assert_eq!(parse(" 9 , 1 - 2", 10).unwrap(), [1, 2, 9]);
        assert_eq!(parse("5,1-2,2", 10).unwrap(), [1, 2, 2, 5]);
        assert_eq!(format(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
        assert_eq!(format(&[4]), "4");
        assert_eq!(format(&[]), "");
        let ids = [0, 1, 2, 4, 5, 9];
        assert_eq!(parse(&format(&ids), 10).unwrap(), ids);
    }

    #[test]
    fn bad_lists_say_what_is_wrong() {
        let error = |text: &str| parse(text, 10).unwrap_err().0;
        assert_eq!(error("x"), "`x` is not a vehicle id");
        assert_eq!(error(""), "`` is not a vehicle id");
        assert_eq!(error("1,,2"), "`` is not a vehicle id");
        assert_eq!(error("3-1"), "empty vehicle range `3-1`");
        assert_eq!(error("0-5,6-11"), "`0-5,6-11` is 12 vehicles: at most 10");
        assert_eq!(
            error("0-4294967295"),
            "`0-4294967295` is 4294967296 vehicles: at most 10"
        );
    }
}
