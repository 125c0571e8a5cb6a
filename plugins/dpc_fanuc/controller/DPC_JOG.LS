/PROG  DPC_JOG
/ATTR
OWNER		= MNEDITOR;
COMMENT		= "dpc operator jog";
PROG_SIZE	= 0;
CREATE		= DATE 24-01-01  TIME 00:00:00;
MODIFIED	= DATE 24-01-01  TIME 00:00:00;
FILE_NAME	= ;
VERSION		= 0;
LINE_COUNT	= 7;
MEMORY_SIZE	= 0;
PROTECT		= READ_WRITE;
TCD:  STACK_SIZE	= 0,
      TASK_PRIORITY	= 50,
      TIME_SLICE	= 0,
      BUSY_LAMP_OFF	= 0,
      ABORT_REQUEST	= 0,
      PAUSE_REQUEST	= 0;
DEFAULT_GROUP	= 1,*,*,*,*;
CONTROL_CODE	= 00000000 00000000;
/MN
   1:  !UNTESTED ON A CONTROLLER ;
   2:  !teaching: the operator jogs to ;
   3:  !the target shown on the PC, ;
   4:  !then resumes this program ;
   5:  MESSAGE[dpc: jog to the target] ;
   6:  MESSAGE[then press FWD/resume] ;
   7:  PAUSE ;
/POS
/END
