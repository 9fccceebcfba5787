//! Privileged experts: drif's carrot planner for instruction following and the DDP teacher
//! for the orchard.

pub mod carrot;
pub mod ddp;
pub mod labels;
pub mod orchard_teacher;
pub mod searching_teacher;

pub use carrot::{CarrotParams, CarrotPlanner};
pub use searching_teacher::{SearchingTeacher, SearchingTeacherParams, TeacherMode};
