//! Readers for Project Aria Machine Perception Services (MPS) outputs, by their published column names:
//! `closed_loop_trajectory.csv`, `semidense_points.csv(.gz)` and `general_eye_gaze.csv` (both the old
//! `yaw_rads_cpf` form and the newer `left_yaw_rads_cpf` / `right_yaw_rads_cpf` vergence form).
//! Every error names the file, the line (1-based, the header is line 1) and the column.

use std::io::Read;
use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::error::DataError;

/// Quaternions further than this from unit norm are refused rather than silently normalised.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Default confidence filter of semi-dense points, as projectaria-tools' `filter_points_from_confidence`.
pub const DEFAULT_MAX_INV_DIST_STD: f64 = 5e-4;
/// Default maximum distance standard deviation (m) of a kept semi-dense point.
pub const DEFAULT_MAX_DIST_STD_M: f64 = 5e-3;

/// One pose of the closed-loop trajectory: T_world_device at a device timestamp.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryPose {
    pub tracking_timestamp_us: i64,
    pub t_world_device: Isometry3<f64>,
}

/// One semi-dense point in the world frame with its uncertainty.
#[derive(Debug, Clone, PartialEq)]
pub struct SemiDensePoint {
    pub uid: u64,
    pub position_world: Vector3<f64>,
    pub inv_dist_std: f64,
    pub dist_std_m: f64,
}

/// One eye-gaze sample in the central pupil frame (CPF): combined yaw, pitch and depth.
#[derive(Debug, Clone, PartialEq)]
pub struct EyeGaze {
    pub tracking_timestamp_us: i64,
    pub yaw_rad: f64,
    pub pitch_rad: f64,
    /// Vergence depth (m); 0 where MPS did not estimate it.
    pub depth_m: f64,
}

impl EyeGaze {
    /// Unit gaze direction in CPF, as projectaria-tools: normalise (tan yaw, tan pitch, 1).
    pub fn direction_cpf(&self) -> Vector3<f64> {
        Vector3::new(self.yaw_rad.tan(), self.pitch_rad.tan(), 1.0).normalize()
    }
}

/// A CSV table read into memory with its header, for lookups by column name.
struct Table<'a> {
    file: &'a Path,
    header: Vec<String>,
    rows: Vec<(usize, csv::StringRecord)>,
}

impl<'a> Table<'a> {
    fn read(file: &'a Path, reader: impl Read) -> Result<Self, DataError> {
        let mut csv = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_reader(reader);
        let header: Vec<String> = csv
            .headers()
            .map_err(|e| Self::csv_error(file, e))?
            .iter()
            .map(str::to_string)
            .collect();
        let mut rows = Vec::new();
        for record in csv.records() {
            let record = record.map_err(|e| Self::csv_error(file, e))?;
            let line = record.position().map(|p| p.line() as usize).unwrap_or(0);
            rows.push((line, record));
        }
        Ok(Self { file, header, rows })
    }

    fn csv_error(file: &Path, e: csv::Error) -> DataError {
        let line = e.position().map(|p| p.line() as usize).unwrap_or(0);
        DataError::parse(file, line, None, e.to_string())
    }

    fn has(&self, name: &str) -> bool {
        self.header.iter().any(|h| h == name)
    }

    fn column(&self, name: &str) -> Result<usize, DataError> {
        self.header.iter().position(|h| h == name).ok_or_else(|| {
            DataError::parse(
                self.file,
                1,
                Some(name),
                format!("missing column (header has {:?})", self.header),
            )
        })
    }

    fn columns<const N: usize>(
        &self,
        names: [&'static str; N],
    ) -> Result<[(usize, &'static str); N], DataError> {
        let mut out = [(0, ""); N];
        for (slot, name) in out.iter_mut().zip(names) {
            *slot = (self.column(name)?, name);
        }
        Ok(out)
    }

    fn value<T: std::str::FromStr>(
        &self,
        line: usize,
        record: &csv::StringRecord,
        column: (usize, &str),
    ) -> Result<T, DataError>
    where
        T::Err: std::fmt::Display,
    {
        let text = record
            .get(column.0)
            .ok_or_else(|| DataError::parse(self.file, line, Some(column.1), "missing value"))?;
        text.parse::<T>().map_err(|e| {
            DataError::parse(
                self.file,
                line,
                Some(column.1),
                format!("cannot parse '{text}': {e}"),
            )
        })
    }

    fn finite(
        &self,
        line: usize,
        record: &csv::StringRecord,
        column: (usize, &str),
    ) -> Result<f64, DataError> {
        let v: f64 = self.value(line, record, column)?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(DataError::parse(
                self.file,
                line,
                Some(column.1),
                format!("not finite: {v}"),
            ))
        }
    }
}

fn open(file: &Path) -> Result<Box<dyn Read>, DataError> {
    let f = std::fs::File::open(file).map_err(|e| DataError::io(file, e))?;
    if file.extension().is_some_and(|e| e == "gz") {
        Ok(Box::new(flate2::read::GzDecoder::new(
            std::io::BufReader::new(f),
        )))
    } else {
        Ok(Box::new(std::io::BufReader::new(f)))
    }
}

/// Reads `closed_loop_trajectory.csv` (sorted by time on return).
pub fn read_closed_loop_trajectory(file: &Path) -> Result<Vec<TrajectoryPose>, DataError> {
    let table = Table::read(file, open(file)?)?;
    let [t, tx, ty, tz, qx, qy, qz, qw] = table.columns([
        "tracking_timestamp_us",
        "tx_world_device",
        "ty_world_device",
        "tz_world_device",
        "qx_world_device",
        "qy_world_device",
        "qz_world_device",
        "qw_world_device",
    ])?;
    let mut poses = Vec::with_capacity(table.rows.len());
    for (line, record) in &table.rows {
        let line = *line;
        let q = Quaternion::new(
            table.finite(line, record, qw)?,
            table.finite(line, record, qx)?,
            table.finite(line, record, qy)?,
            table.finite(line, record, qz)?,
        );
        if (q.norm() - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(DataError::parse(
                file,
                line,
                Some("qw_world_device"),
                format!("quaternion norm {} is not 1", q.norm()),
            ));
        }
        let translation = Translation3::new(
            table.finite(line, record, tx)?,
            table.finite(line, record, ty)?,
            table.finite(line, record, tz)?,
        );
        poses.push(TrajectoryPose {
            tracking_timestamp_us: table.value(line, record, t)?,
            t_world_device: Isometry3::from_parts(translation, UnitQuaternion::from_quaternion(q)),
        });
    }
    poses.sort_by_key(|p| p.tracking_timestamp_us);
    Ok(poses)
}

/// Reads `semidense_points.csv.gz` (or an uncompressed `.csv`), keeping points whose uncertainty is within
/// `max_inv_dist_std` and `max_dist_std_m`; returns the kept points and how many were filtered out.
pub fn read_semidense_points(
    file: &Path,
    max_inv_dist_std: f64,
    max_dist_std_m: f64,
) -> Result<(Vec<SemiDensePoint>, usize), DataError> {
    let table = Table::read(file, open(file)?)?;
    let [uid, px, py, pz, inv, dist] = table.columns([
        "uid",
        "px_world",
        "py_world",
        "pz_world",
        "inv_dist_std",
        "dist_std",
    ])?;
    let mut points = Vec::with_capacity(table.rows.len());
    let mut filtered = 0;
    for (line, record) in &table.rows {
        let line = *line;
        let point = SemiDensePoint {
            uid: table.value(line, record, uid)?,
            position_world: Vector3::new(
                table.finite(line, record, px)?,
                table.finite(line, record, py)?,
                table.finite(line, record, pz)?,
            ),
            inv_dist_std: table.finite(line, record, inv)?,
            dist_std_m: table.finite(line, record, dist)?,
        };
        if point.inv_dist_std <= max_inv_dist_std && point.dist_std_m <= max_dist_std_m {
            points.push(point);
        } else {
            filtered += 1;
        }
    }
    Ok((points, filtered))
}

/// Reads `general_eye_gaze.csv` (or `personalized_eye_gaze.csv`), sorted by time on return. The newer
/// vergence form gives per-eye yaws; the combined yaw is atan of the mean of their tangents, as
/// projectaria-tools' `compute_depth_and_combined_gaze_direction`.
pub fn read_eye_gaze(file: &Path) -> Result<Vec<EyeGaze>, DataError> {
    let table = Table::read(file, open(file)?)?;
    let t = (
        table.column("tracking_timestamp_us")?,
        "tracking_timestamp_us",
    );
    let pitch = (table.column("pitch_rads_cpf")?, "pitch_rads_cpf");
    let depth = table
        .has("depth_m")
        .then(|| table.column("depth_m").map(|c| (c, "depth_m")))
        .transpose()?;
    enum Yaw {
        Combined((usize, &'static str)),
        PerEye((usize, &'static str), (usize, &'static str)),
    }
    let yaw = if table.has("left_yaw_rads_cpf") {
        Yaw::PerEye(
            (table.column("left_yaw_rads_cpf")?, "left_yaw_rads_cpf"),
            (table.column("right_yaw_rads_cpf")?, "right_yaw_rads_cpf"),
        )
    } else {
        Yaw::Combined((table.column("yaw_rads_cpf")?, "yaw_rads_cpf"))
    };
    let mut gazes = Vec::with_capacity(table.rows.len());
    for (line, record) in &table.rows {
        let line = *line;
        let yaw_rad = match yaw {
            Yaw::Combined(c) => table.finite(line, record, c)?,
            Yaw::PerEye(l, r) => ((table.finite(line, record, l)?.tan()
                + table.finite(line, record, r)?.tan())
                / 2.0)
                .atan(),
        };
        let depth_m = match depth {
            // MPS leaves the depth empty where it has none.
            Some(c) if !record.get(c.0).unwrap_or("").is_empty() => {
                table.finite(line, record, c)?
            }
            _ => 0.0,
        };
        gazes.push(EyeGaze {
            tracking_timestamp_us: table.value(line, record, t)?,
            yaw_rad,
            pitch_rad: table.finite(line, record, pitch)?,
            depth_m,
        });
    }
    gazes.sort_by_key(|g| g.tracking_timestamp_us);
    Ok(gazes)
}

/// Pose at `timestamp_us` by linear interpolation of translation and slerp of rotation between the two
/// nearest trajectory samples; `None` outside the trajectory's time span.
pub fn interpolate_pose(poses: &[TrajectoryPose], timestamp_us: i64) -> Option<Isometry3<f64>> {
    let after = poses.partition_point(|p| p.tracking_timestamp_us < timestamp_us);
    let b = poses.get(after)?;
    if b.tracking_timestamp_us == timestamp_us {
        return Some(b.t_world_device);
    }
    let a = poses.get(after.checked_sub(1)?)?;
    let alpha = (timestamp_us - a.tracking_timestamp_us) as f64
        / (b.tracking_timestamp_us - a.tracking_timestamp_us) as f64;
    let translation = a
        .t_world_device
        .translation
        .vector
        .lerp(&b.t_world_device.translation.vector, alpha);
    let rotation = a
        .t_world_device
        .rotation
        .slerp(&b.t_world_device.rotation, alpha);
    Some(Isometry3::from_parts(translation.into(), rotation))
}

/// The sample nearest in time (`None` when the list is empty or the nearest is further than `max_gap_us`).
pub fn nearest_gaze(gazes: &[EyeGaze], timestamp_us: i64, max_gap_us: i64) -> Option<&EyeGaze> {
    let i = gazes.partition_point(|g| g.tracking_timestamp_us < timestamp_us);
    let candidates = [i.checked_sub(1).and_then(|j| gazes.get(j)), gazes.get(i)];
    candidates
        .into_iter()
        .flatten()
        .min_by_key(|g| (g.tracking_timestamp_us - timestamp_us).abs())
        .filter(|g| (g.tracking_timestamp_us - timestamp_us).abs() <= max_gap_us)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    fn temp_dir(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("aria-data-mps-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    const TRAJ_HEADER: &str = "graph_uid,tracking_timestamp_us,utc_timestamp_ns,tx_world_device,ty_world_device,tz_world_device,qx_world_device,qy_world_device,qz_world_device,qw_world_device,device_linear_velocity_x_device,device_linear_velocity_y_device,device_linear_velocity_z_device,angular_velocity_x_device,angular_velocity_y_device,angular_velocity_z_device,gravity_x_world,gravity_y_world,gravity_z_world,quality_score";

    #[test]
    fn reads_trajectory_and_interpolates() {
        let dir = temp_dir("traj");
        let file = write(
            &dir,
            "closed_loop_trajectory.csv",
            &format!("{TRAJ_HEADER}\nabc,2000,0,1,0,0,0,0,0.7071067811865476,0.7071067811865476,0,0,0,0,0,0,0,0,-9.81,1\nabc,1000,0,0,0,0,0,0,0,1,0,0,0,0,0,0,0,0,-9.81,1\n"),
        );
        let poses = read_closed_loop_trajectory(&file).unwrap();
        assert_eq!(poses[0].tracking_timestamp_us, 1000);
        let mid = interpolate_pose(&poses, 1500).unwrap();
        assert!((mid.translation.vector - Vector3::new(0.5, 0.0, 0.0)).norm() < 1e-12);
        assert!((mid.rotation.angle() - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert!(interpolate_pose(&poses, 2001).is_none());
    }

    #[test]
    fn trajectory_errors_name_file_line_and_column() {
        let dir = temp_dir("traj-bad");
        let file = write(
            &dir,
            "closed_loop_trajectory.csv",
            &format!("{TRAJ_HEADER}\nabc,1000,0,0,0,0,0,0,0,1,0,0,0,0,0,0,0,0,-9.81,1\nabc,2000,0,x,0,0,0,0,0,1,0,0,0,0,0,0,0,0,-9.81,1\n"),
        );
        let err = read_closed_loop_trajectory(&file).unwrap_err().to_string();
        assert!(
            err.contains("closed_loop_trajectory.csv:3 column 'tx_world_device'"),
            "{err}"
        );
        let file = write(
            &dir,
            "missing.csv",
            "tracking_timestamp_us,tx_world_device\n1,2\n",
        );
        let err = read_closed_loop_trajectory(&file).unwrap_err().to_string();
        assert!(
            err.contains("missing.csv:1 column 'ty_world_device'"),
            "{err}"
        );
    }

    #[test]
    fn reads_gzipped_semidense_points_with_confidence_filter() {
        let dir = temp_dir("points");
        let path = dir.join("semidense_points.csv.gz");
        let mut gz = flate2::write::GzEncoder::new(
            std::fs::File::create(&path).unwrap(),
            flate2::Compression::fast(),
        );
        gz.write_all(b"uid,graph_uid,px_world,py_world,pz_world,inv_dist_std,dist_std\n1,g,1.0,2.0,3.0,0.0001,0.001\n2,g,1,2,3,0.01,0.001\n")
            .unwrap();
        gz.finish().unwrap();
        let (points, filtered) =
            read_semidense_points(&path, DEFAULT_MAX_INV_DIST_STD, DEFAULT_MAX_DIST_STD_M).unwrap();
        assert_eq!((points.len(), filtered), (1, 1));
        assert_eq!(points[0].position_world, Vector3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn reads_both_eye_gaze_forms() {
        let dir = temp_dir("gaze");
        let old = write(
            &dir,
            "old.csv",
            "tracking_timestamp_us,yaw_rads_cpf,pitch_rads_cpf,depth_m,yaw_low_rads_cpf,pitch_low_rads_cpf,yaw_high_rads_cpf,pitch_high_rads_cpf\n1000,0.1,-0.2,1.5,0.09,-0.21,0.11,-0.19\n",
        );
        let g = &read_eye_gaze(&old).unwrap()[0];
        // projectaria-tools' get_eyegaze_point_at_depth(0.1, -0.2, 1.5)
        let expected = Vector3::new(0.14679397, -0.29657355, 1.46304329);
        assert!((g.direction_cpf() * g.depth_m - expected).norm() < 1e-7);
        let new = write(
            &dir,
            "new.csv",
            "tracking_timestamp_us,left_yaw_rads_cpf,right_yaw_rads_cpf,pitch_rads_cpf,depth_m,left_yaw_low_rads_cpf,right_yaw_low_rads_cpf,pitch_low_rads_cpf,left_yaw_high_rads_cpf,right_yaw_high_rads_cpf,pitch_high_rads_cpf,tx_left_eye_cpf,ty_left_eye_cpf,tz_left_eye_cpf,tx_right_eye_cpf,ty_right_eye_cpf,tz_right_eye_cpf,session_uid\n1000,0.3,-0.1,-0.2,0.7,0.1,0.05,-0.21,0.13,0.07,-0.19,0.05,0.01,0.002,-0.02,0.003,-0.001,abc\n",
        );
        let g = &read_eye_gaze(&new).unwrap()[0];
        // projectaria-tools' read_eyegaze gives yaw 0.10412286967 for this row
        // (projectaria-tools keeps float32 angles, hence the tolerance)
        assert!((g.yaw_rad - 0.10412286967).abs() < 1e-8, "{}", g.yaw_rad);
        let bad = write(
            &dir,
            "bad.csv",
            "tracking_timestamp_us,pitch_rads_cpf\n1,2\n",
        );
        let err = read_eye_gaze(&bad).unwrap_err().to_string();
        assert!(err.contains("bad.csv:1 column 'yaw_rads_cpf'"), "{err}");
    }
}
