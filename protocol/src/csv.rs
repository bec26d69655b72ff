//! Parameter vectors as CSV, one row per frame: what `encode --parameters` (the values
//! sent, before quantisation) and `decode --parameters` (the values shown) write, so
//! that the two can be compared column by column.

use candide::Auv;
use std::fmt::Write;

/// `frame,theta_h,theta_v,theta_r,t_h,t_v,t_r,<AU names>`: rotations in radians,
/// translations in pels, AU values (the header's units, in its order).
pub fn parameters_csv_header(aus: &[Auv]) -> String {
    let mut line = String::from("frame");
    for name in candide::POSE_PARAMETERS {
        line.push(',');
        line.push_str(name);
    }
    for au in aus {
        line.push(',');
        line.push_str(au.name());
    }
    line.push('\n');
    line
}

/// One frame's row (values at full f32 precision, shortest round-trip form).
pub fn parameters_csv_row(frame: u64, values: &[f32]) -> String {
    let mut line = frame.to_string();
    for v in values {
        let _ = write!(line, ",{v}");
    }
    line.push('\n');
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_rows_line_up() {
        let header = parameters_csv_header(&[Auv::JawDrop]);
        assert_eq!(
            header,
            "frame,theta_h,theta_v,theta_r,t_h,t_v,t_r,jaw_drop\n"
        );
        let row = parameters_csv_row(7, &[0.5, -1.25, 0.0, 3.0, 4.0, 5.0, 0.1]);
        assert_eq!(row, "7,0.5,-1.25,0,3,4,5,0.1\n");
        assert_eq!(header.split(',').count(), row.split(',').count());
    }
}
