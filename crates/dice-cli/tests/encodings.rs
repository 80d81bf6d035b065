//! One simulated sequence written in the four encodings dice reads, TUM (as `dice
//! simulate vo` writes it), KITTI, EuRoC and a ROS 2 bag (MCAP, CDR written here
//! by hand with the `mcap` crate's writer), gives the same labels through each
//! reader (1e-9).

mod common;
use common::*;

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// A TUM trajectory file's poses: (stamp, pose).
fn trajectory(path: &Path) -> Vec<(f64, Isometry3<f64>)> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|f| f.parse().unwrap()).collect();
            let q = UnitQuaternion::from_quaternion(Quaternion::new(v[7], v[4], v[5], v[6]));
            (v[0], Isometry3::from_parts(Translation3::new(v[1], v[2], v[3]), q))
        })
        .collect()
}

fn kitti_row(p: &Isometry3<f64>) -> String {
    let (r, t) = (p.rotation.to_rotation_matrix(), p.translation.vector);
    let row = |i: usize| format!("{:e} {:e} {:e} {:e}", r[(i, 0)], r[(i, 1)], r[(i, 2)], t[i]);
    format!("{} {} {}\n", row(0), row(1), row(2))
}

fn euroc_row(t: f64, p: &Isometry3<f64>) -> String {
    let (v, q) = (p.translation.vector, p.rotation.quaternion());
    format!("{},{:e},{:e},{:e},{:e},{:e},{:e},{:e}\n", ns(t), v.x, v.y, v.z, q.w, q.i, q.j, q.k)
}

fn ns(t: f64) -> u64 {
    (t * 1e6).round() as u64 * 1000
}

/// CDR (little-endian) of the messages the bag holds.
struct Cdr(Vec<u8>);

impl Cdr {
    fn new() -> Self {
        Cdr(vec![0, 1, 0, 0])
    }
    fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend(v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.align(8);
        self.0.extend(v.to_le_bytes());
    }
    fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.0.extend(b);
    }
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend(s.as_bytes());
        self.0.push(0);
    }
    fn header(&mut self, t: f64) {
        let n = ns(t);
        self.u32((n / 1_000_000_000) as u32);
        self.u32((n % 1_000_000_000) as u32);
        self.string("map");
    }
    fn pose_stamped(t: f64, p: &Isometry3<f64>) -> Vec<u8> {
        let mut c = Cdr::new();
        c.header(t);
        let (v, q) = (p.translation.vector, p.rotation.quaternion());
        for x in [v.x, v.y, v.z, q.i, q.j, q.k, q.w] {
            c.f64(x);
        }
        c.0
    }
    fn image(t: f64, png: &Path) -> Vec<u8> {
        let img = image::open(png).unwrap().to_luma8();
        let mut c = Cdr::new();
        c.header(t);
        c.u32(img.height());
        c.u32(img.width());
        c.string("mono8");
        c.0.push(0); // is_bigendian
        c.u32(img.width());
        c.bytes(img.as_raw());
        c.0
    }
}

fn errors(csv: &str) -> Vec<Vec<f64>> {
    label_rows(csv).into_iter().map(|r| r.1).collect()
}

#[test]
fn one_sequence_in_four_encodings_gives_the_same_labels() {
    let tmp = tempfile::tempdir().unwrap();
    let sim = tmp.path().join("sim");
    simulate_crowded_loop(&sim, 30, 9);
    let tum = sim.join("tum");
    let (truth, estimate) = (trajectory(&tum.join("groundtruth.txt")), trajectory(&tum.join("estimate.txt")));
    let stamps: Vec<f64> = truth.iter().map(|p| p.0).collect();

    // KITTI: poses by frame index.
    let kitti = tmp.path().join("kitti");
    std::fs::create_dir_all(kitti.join("image_0")).unwrap();
    let times: String = stamps.iter().map(|t| format!("{t:.6}\n")).collect();
    std::fs::write(kitti.join("times.txt"), times).unwrap();
    std::fs::write(kitti.join("poses.txt"), truth.iter().map(|p| kitti_row(&p.1)).collect::<String>()).unwrap();
    std::fs::write(kitti.join("estimate.txt"), estimate.iter().map(|p| kitti_row(&p.1)).collect::<String>()).unwrap();

    // EuRoC: the camera at the body (T_BS = I), stamps in ns.
    let euroc = tmp.path().join("euroc");
    std::fs::create_dir_all(euroc.join("mav0/cam0/data")).unwrap();
    std::fs::create_dir_all(euroc.join("mav0/state_groundtruth_estimate0")).unwrap();
    let frames: String = stamps.iter().map(|&t| format!("{},{}.png\n", ns(t), ns(t))).collect();
    std::fs::write(euroc.join("mav0/cam0/data.csv"), format!("#timestamp [ns],filename\n{frames}")).unwrap();
    let identity = "T_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0,\n         0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\n";
    std::fs::write(euroc.join("mav0/cam0/sensor.yaml"), identity).unwrap();
    let rows = |poses: &[(f64, Isometry3<f64>)]| poses.iter().map(|(t, p)| euroc_row(*t, p)).collect::<String>();
    std::fs::write(euroc.join("mav0/state_groundtruth_estimate0/data.csv"), rows(&truth)).unwrap();
    std::fs::write(euroc.join("estimate.csv"), rows(&estimate)).unwrap();

    // A ROS 2 bag: the frames as mono8 Images, both trajectories as PoseStamped.
    let bag = tmp.path().join("sim.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&bag).unwrap())).unwrap();
        let none = BTreeMap::new();
        let image = w.add_schema("sensor_msgs/msg/Image", "ros2msg", b"").unwrap();
        let pose = w.add_schema("geometry_msgs/msg/PoseStamped", "ros2msg", b"").unwrap();
        let channels = [
            w.add_channel(image, "/camera", "cdr", &none).unwrap(),
            w.add_channel(pose, "/truth", "cdr", &none).unwrap(),
            w.add_channel(pose, "/estimate", "cdr", &none).unwrap(),
        ];
        for (k, &t) in stamps.iter().enumerate() {
            let messages = [
                Cdr::image(t, &sim.join(format!("frames/{k:06}.png"))),
                Cdr::pose_stamped(t, &truth[k].1),
                Cdr::pose_stamped(t, &estimate[k].1),
            ];
            for (c, m) in channels.iter().zip(&messages) {
                let header = mcap::records::MessageHeader {
                    channel_id: *c,
                    sequence: k as u32,
                    log_time: ns(t),
                    publish_time: ns(t),
                };
                w.write_to_known_channel(&header, m).unwrap();
            }
        }
        w.finish().unwrap();
    }

    let want = errors(&ok(&["labels", "--data", s(&tum)]));
    assert_eq!(want.len(), 30);
    let down = ["--camera-mount", "down"];
    let kitti_labels = errors(&ok(&[&["labels", "--data", s(&kitti)][..], &down].concat()));
    let euroc_labels = errors(&ok(&[&["labels", "--data", s(&euroc)][..], &down].concat()));
    let set = tmp.path().join("bag-set/labels.csv");
    let topics = ["--image-topic", "/camera", "--groundtruth-topic", "/truth", "--estimate-topic", "/estimate"];
    ok(&[&["labels", "--data", s(&bag), "-o", s(&set)][..], &topics, &down].concat());
    let bag_labels = errors(&std::fs::read_to_string(&set).unwrap());
    for (name, got) in [("KITTI", kitti_labels), ("EuRoC", euroc_labels), ("bag", bag_labels)] {
        assert_eq!(got.len(), want.len(), "{name}");
        for (g, w) in got.iter().zip(&want) {
            assert!(g.iter().zip(w).all(|(a, b)| (a - b).abs() < 1e-9), "{name}: {g:?} vs {w:?}");
        }
    }
    // The bag's frames are the simulator's, pixel for pixel.
    let (a, b) = (
        image::open(sim.join("frames/000007.png")).unwrap(),
        image::open(tmp.path().join("bag-set/frames/000007.png")).unwrap(),
    );
    assert_eq!(a.to_luma8(), b.to_luma8());
}
