//! Body meshes in the results file and the sidecar: what the recorder writes of the bodies'
//! surfaces reads back as exactly those surfaces, the per-node strain is the mean relative
//! extension of the springs at the node, and the XDMF sidecar is valid XML that names every
//! field and mesh dataset of the file and nothing the file lacks.
#![cfg(feature = "hdf5")]

use std::collections::BTreeSet;

use anyhow::{Context, Result, ensure};
use ciliasim::output::{BodyMesh, FieldGeometry, OutputError, Recorder, RunMetadata};
use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::{Simulation, open_backend};
use ciliasim::solid::{SpringNetwork, Surface, SurfaceMesh};
use glam::DVec3;

/// One short cilium and one small particle in a small box (about a second of debug build).
const SCENE: &str = r#"
[domain]
size = [16, 20, 16]
[cilia]
pattern = { count = [1, 1], spacing = 16.0, origin = [5.0, 0.0, 8.0] }
length = 12.0
[actuation]
angular_frequency = 0.01
force = 0.02
[[particle]]
center = [11.0, 10.0, 8.0]
radius = 3.0
[run]
steps = 10
backend = "cpu"
"#;

/// The meshes of every body of `sim`, cilia first, as the run records them.
fn meshes(sim: &Simulation) -> Vec<(String, SurfaceMesh)> {
    let solids = sim.solids().expect("the scene has bodies");
    solids
        .bodies()
        .zip(solids.body_names())
        .map(|((net, tri), (name, _))| {
            (
                name,
                SurfaceMesh::of(net, &Surface::from_triangles(tri.to_vec())),
            )
        })
        .collect()
}

fn views(meshes: &[(String, SurfaceMesh)]) -> Vec<BodyMesh<'_>> {
    meshes
        .iter()
        .map(|(name, m)| BodyMesh {
            name,
            nodes: &m.nodes,
            triangles: &m.triangles,
            positions: &m.positions,
            velocities: &m.velocities,
            strain: &m.strain,
        })
        .collect()
}

#[test]
fn recorded_meshes_read_back_as_the_bodies_surfaces_and_the_sidecar_names_every_dataset()
-> Result<()> {
    let src = SceneSource::parse(SCENE, "meshes.toml")?;
    let plan = Plan::from_scene(&src)?;
    let size = plan.layout.size;
    let fluid = open_backend(&plan, BackendChoice::Cpu)?;
    let mut sim = Simulation::new(plan, fluid)?;
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("meshes.h5");
    let geometry = FieldGeometry {
        size,
        origin: [0.5; 3],
        spacing: 1.0,
    };
    let mut rec = Recorder::create(&path, &RunMetadata::default(), &geometry)?;
    let mut records = Vec::new();
    for step in [3u64, 6] {
        while sim.step_count() < step {
            sim.step()?;
        }
        let m = meshes(&sim);
        rec.write_meshes(step, step as f64, &views(&m))?;
        records.push((step, m));
    }
    let cells = geometry.cells();
    rec.write_snapshot(6, 6.0, &vec![1.0f32; cells], &vec![[0.0f32; 3]; cells])?;
    let xmf = rec.xdmf_path().to_path_buf();
    rec.finish(6, 0.1, "completed")?;

    // The file against the bodies: the topology, mapped back through the node list, is the
    // body's closed surface, and every position is the node's, bit for bit (f64 written as f64).
    let file = hdf5::File::open(&path)?;
    let solids = sim.solids().context("bodies")?;
    let boundaries: Vec<&[[u32; 3]]> = solids.bodies().map(|(_, tri)| tri).collect();
    assert_eq!(boundaries.len(), 2, "one cilium and one particle");
    for (b, boundary) in boundaries.iter().enumerate() {
        let nodes: Vec<u32> = file
            .dataset(&format!("meshes/body_{b}/nodes"))?
            .read_raw()?;
        let tri = file.dataset(&format!("meshes/body_{b}/triangles"))?;
        assert_eq!(tri.shape(), vec![boundary.len(), 3]);
        let tri: Vec<u32> = tri.read_raw()?;
        let mapped: Vec<[u32; 3]> = tri
            .chunks_exact(3)
            .map(|t| [0, 1, 2].map(|k| nodes[t[k] as usize]))
            .collect();
        assert_eq!(&mapped, *boundary, "body {b}: the surface the fluid sees");
        let name: hdf5::types::VarLenUnicode = file
            .group(&format!("meshes/body_{b}"))?
            .attr("name")?
            .read_scalar()?;
        assert_eq!(name.as_str(), records[0].1[b].0);
        let m = nodes.len();
        let position = file.dataset(&format!("meshes/body_{b}/position"))?;
        let strain = file.dataset(&format!("meshes/body_{b}/strain"))?;
        assert_eq!(position.shape(), vec![2, 3 * m], "one row per record");
        assert_eq!(strain.shape(), vec![2, m]);
        let position: Vec<f64> = position.read_raw()?;
        let strain: Vec<f64> = strain.read_raw()?;
        for (row, (_, rec)) in records.iter().enumerate() {
            let x = &position[row * 3 * m..(row + 1) * 3 * m];
            assert_eq!(x, rec[b].1.positions.as_flattened(), "body {b} row {row}");
            assert_eq!(
                &strain[row * m..(row + 1) * m],
                rec[b].1.strain,
                "body {b} row {row}"
            );
        }
        // The last record is the bodies' state now.
        let net = if b == 0 {
            &solids.cilia()[0].network
        } else {
            &solids.particles()[0].network
        };
        let last = &position[3 * m..];
        let expected: Vec<f64> = nodes
            .iter()
            .flat_map(|&n| net.positions()[n as usize].to_array())
            .collect();
        assert_eq!(last, expected.as_slice(), "body {b} at step 6");
    }
    // The cilium bent between the records: a test of positions must see motion.
    let moved = records[0].1[0]
        .1
        .positions
        .iter()
        .zip(&records[1].1[0].1.positions)
        .map(|(a, b)| (DVec3::from(*a) - DVec3::from(*b)).length())
        .fold(0.0, f64::max);
    assert!(moved > 0.0, "the cilium should move between steps 3 and 6");

    // The sidecar: valid XML, every HDF reference exists with the stated shape, and every field
    // and mesh dataset of the file is referenced.
    let text = std::fs::read_to_string(&xmf)?;
    // The sidecar declares the XDMF DTD, which roxmltree refuses unless allowed.
    let options = roxmltree::ParsingOptions {
        allow_dtd: true,
        ..Default::default()
    };
    let doc = roxmltree::Document::parse_with_options(&text, options)
        .context("the sidecar should be valid XML")?;
    let mut named = BTreeSet::new();
    for item in doc
        .descendants()
        .filter(|n| n.has_tag_name("DataItem") && n.attribute("Format") == Some("HDF"))
    {
        let reference = item.text().context("a DataItem names its dataset")?.trim();
        let (h5, dataset) = reference.split_once(':').context("file:dataset")?;
        assert_eq!(h5, "meshes.h5", "relative, so the pair can be moved");
        let dims: Vec<usize> = item
            .attribute("Dimensions")
            .context("Dimensions")?
            .split(' ')
            .map(str::parse)
            .collect::<Result<_, _>>()?;
        let ds = file
            .dataset(dataset)
            .with_context(|| format!("the sidecar names {dataset}, which the file lacks"))?;
        assert_eq!(ds.shape(), dims, "{dataset}");
        named.insert(dataset.trim_start_matches('/').to_string());
    }
    let steps: Vec<u64> = file.dataset("meshes/step")?.read_raw()?;
    assert_eq!(steps, [3, 6]);
    // The time axis of the records is stated in the sidecar's Time elements, not as a dataset.
    let mut in_file = BTreeSet::from(["meshes/step".to_string(), "meshes/time".to_string()]);
    named.extend(in_file.clone());
    let mut groups = vec!["fields".to_string(), "meshes".to_string()];
    while let Some(g) = groups.pop() {
        for name in file.group(&g)?.member_names()? {
            let path = format!("{g}/{name}");
            if file.dataset(&path).is_ok() {
                in_file.insert(path);
            } else {
                groups.push(path);
            }
        }
    }
    ensure!(!in_file.is_empty(), "the visit found no datasets");
    assert_eq!(
        named, in_file,
        "the sidecar names exactly the datasets there are"
    );
    let bodies = doc
        .descendants()
        .find(|n| n.attribute("Name") == Some("bodies"))
        .context("a bodies collection")?;
    assert_eq!(bodies.attribute("CollectionType"), Some("Temporal"));
    let times: Vec<&str> = bodies
        .children()
        .filter(|n| n.has_tag_name("Grid"))
        .filter_map(|g| g.children().find(|n| n.has_tag_name("Time")))
        .filter_map(|t| t.attribute("Value"))
        .collect();
    assert_eq!(times, ["3.0", "6.0"]);
    // Each record selects its own row: the hyperslab's start row is the record's index.
    for (row, record) in bodies
        .children()
        .filter(|n| n.has_tag_name("Grid"))
        .enumerate()
    {
        let slabs: Vec<_> = record
            .descendants()
            .filter(|n| n.attribute("ItemType") == Some("HyperSlab"))
            .collect();
        assert_eq!(
            slabs.len(),
            2 * 3,
            "position, velocity, strain of two bodies"
        );
        for slab in slabs {
            let start = slab
                .children()
                .find(|n| n.has_tag_name("DataItem"))
                .and_then(|n| n.text())
                .context("a hyperslab starts with its start, stride and count")?;
            assert!(
                start.starts_with(&format!("{row} 0 1 1 1 ")),
                "record {row}: {start}"
            );
        }
    }
    Ok(())
}

/// Strain of a chain of three nodes: spring 0-1 stretched from 1 to 1.1 (+10 %), spring 1-2
/// squeezed from 2 to 1.6 (-20 %). By hand: node 0 reads +0.1, node 2 -0.2, the middle node the
/// mean of the two, -0.05. Exact up to rounding of the lengths (1e-12).
#[test]
fn the_strain_of_a_node_is_the_mean_relative_extension_of_its_springs() -> Result<()> {
    let mut net = SpringNetwork::new();
    for x in [0.0, 1.1, 2.7] {
        net.add_node(DVec3::new(x, 0.0, 0.0), 1.0, false)?;
    }
    net.add_spring_with_rest_length(0, 1, 1.0, 1.0)?;
    net.add_spring_with_rest_length(1, 2, 1.0, 2.0)?;
    let strain = net.node_strain();
    for (got, want) in strain.iter().zip([0.1, -0.05, -0.2]) {
        assert!((got - want).abs() < 1e-12, "{strain:?}");
    }
    Ok(())
}

/// A later record whose topology differs from the first, or whose triangles point past its
/// nodes, is refused with the body named, and nothing of it is written.
#[test]
fn a_mesh_record_with_another_topology_or_bad_corners_is_refused() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("bad.h5");
    let geometry = FieldGeometry {
        size: [2, 2, 2],
        origin: [0.5; 3],
        spacing: 1.0,
    };
    let mut rec = Recorder::create(&path, &RunMetadata::default(), &geometry)?;
    let x = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let mesh = |triangles: &'static [[u32; 3]]| BodyMesh {
        name: "cilium 0",
        nodes: &[0, 1, 2],
        triangles,
        positions: &x,
        velocities: &x,
        strain: &[0.0; 3],
    };
    let bad = rec.write_meshes(0, 0.0, &[mesh(&[[0, 1, 3]])]);
    assert!(
        matches!(&bad, Err(OutputError::Mesh { reason, .. }) if reason.contains("triangle 0") && reason.contains("cilium 0")),
        "{bad:?}"
    );
    rec.write_meshes(1, 1.0, &[mesh(&[[0, 1, 2]])])?;
    let again = rec.write_meshes(1, 1.0, &[mesh(&[[0, 1, 2]])]);
    assert!(
        matches!(&again, Err(OutputError::Mesh { reason, .. }) if reason.contains("step 1")),
        "{again:?}"
    );
    let changed = rec.write_meshes(2, 2.0, &[mesh(&[[0, 2, 1]])]);
    assert!(
        matches!(&changed, Err(OutputError::Mesh { reason, .. }) if reason.contains("body 0")),
        "{changed:?}"
    );
    rec.finish(2, 0.0, "completed")?;
    let file = hdf5::File::open(&path)?;
    let steps: Vec<u64> = file.dataset("meshes/step")?.read_raw()?;
    assert_eq!(steps, [1], "only the good record is kept");
    assert_eq!(file.dataset("meshes/body_0/position")?.shape(), vec![1, 9]);
    Ok(())
}

/// Frequent mesh records do not rewrite the sidecar at every record (it grows with each, so that
/// would cost time quadratic in the records): the first record writes it, later ones within 2 s
/// leave it, and `finish` brings it up to date with every record.
#[test]
fn frequent_mesh_records_rewrite_the_sidecar_at_most_every_two_seconds_and_at_finish() -> Result<()>
{
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("often.h5");
    let geometry = FieldGeometry {
        size: [2, 2, 2],
        origin: [0.5; 3],
        spacing: 1.0,
    };
    let mut rec = Recorder::create(&path, &RunMetadata::default(), &geometry)?;
    let x = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let mesh = BodyMesh {
        name: "particle 0",
        nodes: &[0, 1, 2],
        triangles: &[[0, 1, 2]],
        positions: &x,
        velocities: &x,
        strain: &[0.0; 3],
    };
    for step in 1..=3u64 {
        rec.write_meshes(step, step as f64, &[mesh])?;
    }
    let xmf = rec.xdmf_path().to_path_buf();
    let records = |text: &str| text.matches("CollectionType=\"Spatial\"").count();
    // Three records within far less than 2 s of each other: only the first is described yet.
    assert_eq!(records(&std::fs::read_to_string(&xmf)?), 1);
    rec.finish(3, 0.0, "completed")?;
    assert_eq!(records(&std::fs::read_to_string(&xmf)?), 3);
    Ok(())
}
