//! Property test of the folder walk behind `dice predict FOLDER`: over random trees
//! of folders, images, links to images, links to folders (to a parent, to
//! itself, several of them), dangling links and FIFOs named like images, the walk
//! ends within a time bound, never panics, refuses a FIFO by name, and lists each
//! image file once.

use std::collections::HashSet;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use dice_data::dataset::image_folder;
use proptest::prelude::*;

/// One entry of a random tree: where it goes (an index into the folders made so
/// far) and what it is.
#[derive(Clone, Debug)]
enum Node {
    Folder,
    Image,
    /// A link to the `k`-th image made so far (if any).
    LinkToImage(usize),
    /// A link to the `k`-th folder made so far: a parent, itself, a sibling.
    LinkToFolder(usize),
    Dangling,
    Fifo,
}

fn node() -> impl Strategy<Value = (usize, Node)> {
    let kind = prop_oneof![
        3 => Just(Node::Folder),
        4 => Just(Node::Image),
        2 => (0usize..8).prop_map(Node::LinkToImage),
        3 => (0usize..8).prop_map(Node::LinkToFolder),
        1 => Just(Node::Dangling),
        1 => Just(Node::Fifo),
    ];
    (0usize..8, kind)
}

fn mkfifo(path: &Path) {
    let status = std::process::Command::new("mkfifo").arg(path).status().expect("mkfifo runs");
    assert!(status.success());
}

/// Builds the tree under `root`; returns the image files made (not links) and whether a FIFO was.
fn build(root: &Path, nodes: &[(usize, Node)]) -> (Vec<PathBuf>, bool) {
    let mut folders = vec![root.to_path_buf()];
    let mut images = Vec::new();
    let mut fifo = false;
    for (i, (at, node)) in nodes.iter().enumerate() {
        let parent = folders[at % folders.len()].clone();
        match node {
            Node::Folder => {
                let f = parent.join(format!("d{i}"));
                std::fs::create_dir(&f).unwrap();
                folders.push(f);
            }
            Node::Image => {
                let f = parent.join(format!("i{i}.png"));
                image::GrayImage::new(2, 2).save(&f).unwrap();
                images.push(f);
            }
            Node::LinkToImage(k) if !images.is_empty() => {
                std::os::unix::fs::symlink(&images[k % images.len()], parent.join(format!("l{i}.png"))).unwrap();
            }
            Node::LinkToImage(_) => {}
            Node::LinkToFolder(k) => {
                std::os::unix::fs::symlink(&folders[k % folders.len()], parent.join(format!("f{i}.png"))).unwrap();
                std::os::unix::fs::symlink(&folders[k % folders.len()], parent.join(format!("up{i}"))).unwrap();
            }
            Node::Dangling => {
                std::os::unix::fs::symlink(root.join("nothing"), parent.join(format!("x{i}.png"))).unwrap()
            }
            Node::Fifo => {
                mkfifo(&parent.join(format!("p{i}.png")));
                fifo = true;
            }
        }
    }
    (images, fifo)
}

proptest! {
    #![proptest_config(proptest::test_runner::Config::with_cases(
        std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse::<u32>().ok()).map_or(200, |n| (n / 80).max(200))
    ))]
    #[test]
    fn the_walk_ends_lists_each_image_once_and_refuses_fifos(nodes in prop::collection::vec(node(), 0..24)) {
        let dir = tempfile::tempdir().unwrap();
        let (images, fifo) = build(dir.path(), &nodes);
        let started = Instant::now();
        let listed = image_folder(dir.path());
        prop_assert!(started.elapsed() < Duration::from_secs(5), "the walk took {:?}", started.elapsed());
        match listed {
            Err(e) if fifo => prop_assert!(e.to_string().contains("not a regular file"), "{e}"),
            Err(e) => prop_assert!(images.is_empty() && e.to_string().contains("no png or jpeg"), "{e}"),
            Ok(data) => {
                prop_assert!(!fifo, "a FIFO named like an image was listed");
                // Each image file once: the listed frames are the files made, by identity.
                let id = |p: &Path| { let m = std::fs::metadata(p).unwrap(); (m.dev(), m.ino()) };
                let listed: Vec<_> = (0..data.len()).map(|i| id(&data.frame_path(i))).collect();
                let unique: HashSet<_> = listed.iter().copied().collect();
                prop_assert_eq!(unique.len(), listed.len(), "an image listed twice");
                let made: HashSet<_> = images.iter().map(|p| id(p)).collect();
                prop_assert_eq!(unique, made);
            }
        }
    }
}
