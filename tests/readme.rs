//! The README's table of scenario keys is the key table's own.

use platoon_model::keys;

#[test]
fn the_readme_shows_every_scenario_key_as_the_key_table_describes_it() {
    let readme = include_str!("../README.md");
    let start = "<!-- keys: made from model/src/keys.rs; tests/readme.rs checks it -->\n";
    let begin = readme.find(start).expect("the README marks its key table") + start.len();
    let end = begin
        + readme[begin..]
            .find("<!-- /keys -->")
            .expect("the key table ends");
    let expected = keys::markdown_table();
    assert!(
        readme[begin..end] == expected,
        "the README's key table is out of date; between the markers it should read:\n{expected}"
    );
}

#[test]
fn no_link_in_the_docs_points_outside_the_repository() {
    // Relative links of the README and docs/ name files that exist.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut pages = vec![root.join("README.md")];
    for entry in std::fs::read_dir(root.join("docs")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "md") {
            pages.push(path);
        }
    }
    for page in pages {
        let text = std::fs::read_to_string(&page).unwrap();
        for (_, rest) in text.match_indices("](").map(|(i, _)| text.split_at(i + 2)) {
            let target = &rest[..rest.find(')').unwrap_or(0)];
            if target.contains("://") || target.starts_with('#') || target.is_empty() {
                continue;
            }
            let file = target.split('#').next().unwrap();
            let resolved = page.parent().unwrap().join(file);
            assert!(
                resolved.exists(),
                "{} links to {target}, which is not in the repository",
                page.display()
            );
        }
    }
}
