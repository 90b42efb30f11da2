//! The README's table of scenario keys is the key table's own, its command
//! synopsis names each command's flags as clap defines them, and its links
//! and the docs' stay inside the repository.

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

/// The long flags (`--name`) in `text`, outside comments, in order.
fn flags(text: &str) -> impl Iterator<Item = String> + '_ {
    let code = text.split('#').next().unwrap_or("");
    code.split(|c: char| !(c.is_ascii_alphanumeric() || c == '-'))
        .filter(|word| word.len() > 2 && word.starts_with("--"))
        .map(str::to_string)
}

/// The long flags `platoon <command> --help` lists, but --help and --version.
fn defined_flags(command: &[&str]) -> std::collections::BTreeSet<String> {
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_platoon"))
        .args(command)
        .arg("--help")
        .output()
        .expect("the binary runs");
    assert!(output.status.success(), "{command:?} --help");
    String::from_utf8_lossy(&output.stdout)
        .lines()
        .filter(|line| line.trim_start().starts_with('-'))
        .filter_map(|line| flags(line).next())
        .filter(|flag| flag != "--help" && flag != "--version")
        .collect()
}

#[test]
fn the_readme_synopsis_names_every_flag_of_every_command_and_no_other() {
    let readme = include_str!("../README.md");
    let begin = readme
        .find("## Commands\n")
        .expect("the README has its commands");
    let end = begin
        + readme[begin..]
            .find("<!-- tests/readme.rs")
            .expect("marked");
    // Each command's lines: `platoon CMD [SUB] ...` and the lines under it.
    let mut written: std::collections::BTreeMap<Vec<&str>, std::collections::BTreeSet<String>> =
        Default::default();
    let mut current: Option<Vec<&str>> = None;
    for line in readme[begin..end].lines() {
        let words: Vec<&str> = line.split_whitespace().collect();
        if words.first() == Some(&"platoon") {
            let mut command = vec![words[1]];
            let subcommands: &[&str] = match words[1] {
                "node" => &["clock", "vehicle", "worker", "recorder"],
                "sweep" => &["merge", "plot", "chart"],
                _ => &[],
            };
            if let Some(sub) = words.get(2).filter(|w| subcommands.contains(w)) {
                command.push(sub);
            }
            current = Some(command);
        } else if !line.starts_with("                ") {
            current = None;
        }
        if let Some(command) = &current {
            written
                .entry(command.clone())
                .or_default()
                .extend(flags(line));
        }
    }
    assert!(written.len() >= 18, "{:?}", written.keys());
    for (command, flags) in &written {
        assert_eq!(
            flags,
            &defined_flags(command),
            "the README's `platoon {}` lines and its --help name different flags",
            command.join(" ")
        );
    }
}
